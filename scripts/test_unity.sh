#!/usr/bin/env bash
# C# client tests: compiles unity_client/Runtime/Core + unity_client/Tests with Mono's mcs (the same files
# Unity compiles), starts a real `iart serve` (temp models dir with a model, temp data dir) and a real
# `iart-bridge --device sim` on free ports, and runs the NUnit tests headless with nunit-console.
# Installs mono-mcs / nunit-console with apt when missing. The servers are always killed at exit.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}

say() { printf '[test_unity] %s\n' "$*"; }
die() { printf '[test_unity] ERROR: %s\n' "$*" >&2; exit 1; }

# ---- toolchain ---------------------------------------------------------------------------------------------
APT_PKGS="mono-mcs nunit-console libnunit-cil-dev"
nunit_dll() {
  local p
  for p in $(dpkg-query -W -f='${Package}\n' 'libnunit-framework*' 2>/dev/null); do
    dpkg -L "$p" 2>/dev/null | grep '/nunit\.framework\.dll$' | grep -v policy | head -n1
  done | head -n1
}
if ! command -v mcs >/dev/null || ! command -v nunit-console >/dev/null || [ -z "$(nunit_dll)" ]; then
  say "installing $APT_PKGS"
  export DEBIAN_FRONTEND=noninteractive
  # shellcheck disable=SC2086
  apt-get install -y $APT_PKGS || { apt-get update && apt-get install -y $APT_PKGS; } \
    || die "could not install $APT_PKGS with apt-get (are you root?)"
fi
NUNIT_DLL=$(nunit_dll)
[ -n "$NUNIT_DLL" ] && [ -f "$NUNIT_DLL" ] || die "nunit.framework.dll not found (dpkg -L libnunit-framework*)"

# ---- compile the C# ------------------------------------------------------------------------------------------
# Outside the package folder: Unity would import DLLs left inside it.
BUILD=${CARGO_TARGET_DIR:-$ROOT/target}/unity_client
mkdir -p "$BUILD"

# Unity needs a .meta beside every file and folder of a package installed from git (immutable): check them.
missing=$(cd unity_client && find . -path '*~' -prune -o -path ./build -prune -o ! -name '*.meta' ! -name '.*' ! -path . -print \
  | while read -r f; do [ -f "$f.meta" ] || echo "$f"; done)
[ -z "$missing" ] || die "unity_client files without a .meta (Unity would ignore them in a git package): $missing"
say "mcs: Runtime/Core + Tests -> $BUILD/Iart.Client.Tests.dll"
# C# 7.2 at most, warnings are errors: the same files must compile in Unity 2021.3.
mcs -langversion:7.2 -warnaserror+ -nowarn:618 -target:library -debug \
  -r:"$NUNIT_DLL" -out:"$BUILD/Iart.Client.Tests.dll" \
  unity_client/Runtime/Core/*.cs unity_client/Tests/*.cs
cp -f "$NUNIT_DLL" "$BUILD/"
# The Core alone must also compile without NUnit (what Runtime/Core/Iart.Client.Core.asmdef ships).
mcs -langversion:7.2 -warnaserror+ -target:library -out:"$BUILD/Iart.Client.Core.dll" unity_client/Runtime/Core/*.cs

# Type-check the UnityEngine side (Runtime/*.cs, the sample) against a signatures-only stub of the UnityEngine
# members it uses: no Unity here, but a typo or a C# 8 construct still fails the run.
mcs -langversion:7.2 -warnaserror+ -target:library -out:"$BUILD/UnityEngineStub.dll" "unity_client/Tests/UnityStub~/UnityEngine.cs"
mcs -langversion:7.2 -warnaserror+ -target:library -r:"$BUILD/UnityEngineStub.dll" -r:"$BUILD/Iart.Client.Core.dll" \
  -out:"$BUILD/Iart.Client.CompileCheck.dll" unity_client/Runtime/*.cs "unity_client/Samples~/BasicTask/"*.cs

# ---- the Rust peers ------------------------------------------------------------------------------------------
# `cargo test` builds every binary the integration tests run (target/debug/iart, target/debug/iart-bridge).
# The same command here is a no-op after scripts/test.sh's test step. `cargo build --bin iart` would not be:
# without the dev-dependencies, features of shared crates (bit-set, regex, rustix) unify differently, and
# tract-core, the slowest crate of the build, was compiled a second time (~8 min of CI on 2 cores).
say "cargo test --no-run (builds iart, iart-bridge as the test step does)"
cargo test --workspace --features iart/ort --no-run
TARGET_DIR=${CARGO_TARGET_DIR:-$ROOT/target}
IART_BIN=$TARGET_DIR/debug/iart
IART_BRIDGE_BIN=$TARGET_DIR/debug/iart-bridge
[ -x "$IART_BIN" ] || die "$IART_BIN was not built (cargo test --workspace --features iart/ort --no-run)"
[ -x "$IART_BRIDGE_BIN" ] || die "$IART_BRIDGE_BIN was not built (cargo test --workspace --features iart/ort --no-run)"

TMP=$(mktemp -d "${TMPDIR:-/tmp}/iart-unity.XXXXXX")
PIDS=()
cleanup() {
  local rc=$?
  for pid in "${PIDS[@]}"; do
    kill -CONT "$pid" 2>/dev/null || true
    kill "$pid" 2>/dev/null || true
  done
  for pid in "${PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
  if [ "$rc" -ne 0 ]; then
    for f in "$TMP"/*.log; do [ -f "$f" ] && { echo "---- $f (last 40 lines)"; tail -n 40 "$f"; }; done
  fi
  rm -rf "$TMP"
  exit "$rc"
}
trap cleanup EXIT INT TERM

mkdir -p "$TMP/models" "$TMP/data"
if [ -f models/default.onnx ]; then
  cp models/default.onnx "$TMP/models/default.onnx"
  # The window the tests expect in WELCOME: the shipped model's own, read with the repo's onnx venv.
  "$ROOT/scripts/pyenv.sh" >/dev/null || die "scripts/pyenv.sh failed: the onnx venv reads the model's window"
  TEST_WINDOW=$("$ROOT/.venv/bin/python" -c 'import onnx, sys
print({p.key: p.value for p in onnx.load(sys.argv[1]).metadata_props}["iart.window"])' models/default.onnx) \
    || die "could not read iart.window from models/default.onnx"
  say "model: models/default.onnx (window $TEST_WINDOW)"
else
  # No shipped model: a seeded random-weight (untrained) model of window 30; enough for protocol tests.
  TEST_WINDOW=30
  "$IART_BIN" harness make-model --out "$TMP/models/default.onnx" --hidden 16 --window "$TEST_WINDOW" --seed 7 \
    || die "no models/default.onnx and \`iart harness make-model\` failed: the server needs a model"
  say "model: random (iart harness make-model)"
fi

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])' 2>/dev/null \
    || echo $((20000 + RANDOM % 30000))
}
wait_port() { # port pid name
  local i
  for i in $(seq 1 200); do
    if (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; then return 0; fi
    kill -0 "$2" 2>/dev/null || die "$3 exited before listening on port $1"
    sleep 0.05
  done
  die "$3 is not listening on port $1 after 10 s"
}

SERVER_PORT=$(free_port)
RUST_LOG=${RUST_LOG:-warn} "$IART_BIN" serve --addr "127.0.0.1:$SERVER_PORT" --models "$TMP/models" --data "$TMP/data" \
  >"$TMP/serve.log" 2>&1 &
PIDS+=($!)
wait_port "$SERVER_PORT" "${PIDS[-1]}" "iart serve"

BRIDGE_PORT=$(free_port)
while [ "$BRIDGE_PORT" = "$SERVER_PORT" ]; do BRIDGE_PORT=$(free_port); done
IART_BRIDGE_ARGS=${IART_BRIDGE_ARGS:---device sim}
# shellcheck disable=SC2086
RUST_LOG=${RUST_LOG:-warn} "$IART_BRIDGE_BIN" --addr "127.0.0.1:$BRIDGE_PORT" $IART_BRIDGE_ARGS >"$TMP/bridge.log" 2>&1 &
PIDS+=($!)
wait_port "$BRIDGE_PORT" "${PIDS[-1]}" "iart-bridge"
say "iart serve on 127.0.0.1:$SERVER_PORT, iart-bridge on 127.0.0.1:$BRIDGE_PORT"

export IART_SERVER_ADDR=127.0.0.1:$SERVER_PORT
export IART_BRIDGE_ADDR=127.0.0.1:$BRIDGE_PORT
export IART_BIN IART_BRIDGE_BIN IART_BRIDGE_ARGS
export IART_MODELS_DIR=$TMP/models
export IART_TEST_WINDOW=$TEST_WINDOW
export IART_DATA_DIR=$TMP/data
export IART_VECTORS_DIR=$ROOT/protocol/vectors
export IART_REQUIRE_INTEGRATION=1
export IART_REQUIRE_VECTORS=1
export RUST_LOG=${RUST_LOG:-warn}

say "nunit-console"
cd "$BUILD"
nunit-console -nologo -labels Iart.Client.Tests.dll -xml="$BUILD/TestResult.xml"
