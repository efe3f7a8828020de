#!/usr/bin/env bash
# C# client tests: compiles unity_client/Runtime/Core + unity_client/Tests with Mono's mcs (the same files
# Unity compiles), starts a real `iart serve` (temp models dir with a model, temp data dir), two more with TLS
# (throwaway certificates made with openssl; one of them mutual TLS) and a real `iart-bridge --device sim` on
# free ports, plus two plaintext nodes (own data dirs, the same models dir) behind HAProxy in TCP mode, and
# runs the NUnit tests headless with nunit-console.
# Installs mono-mcs / nunit-console / openssl / haproxy with apt when missing. The servers are always killed at
# exit.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}

say() { printf '[test_unity] %s\n' "$*"; }
die() { printf '[test_unity] ERROR: %s\n' "$*" >&2; exit 1; }

# ---- toolchain ---------------------------------------------------------------------------------------------
APT_PKGS="mono-mcs nunit-console libnunit-cil-dev openssl"
nunit_dll() {
  local p
  for p in $(dpkg-query -W -f='${Package}\n' 'libnunit-framework*' 2>/dev/null); do
    dpkg -L "$p" 2>/dev/null | grep '/nunit\.framework\.dll$' | grep -v policy | head -n1
  done | head -n1
}
if ! command -v mcs >/dev/null || ! command -v nunit-console >/dev/null || [ -z "$(nunit_dll)" ] \
  || ! command -v openssl >/dev/null; then
  say "installing $APT_PKGS"
  export DEBIAN_FRONTEND=noninteractive
  # shellcheck disable=SC2086
  apt-get install -y $APT_PKGS || { apt-get update && apt-get install -y $APT_PKGS; } \
    || die "could not install $APT_PKGS with apt-get (are you root?)"
fi
# HAProxy, for the two-node deployment (Debian puts it in /usr/sbin, not always on a user's PATH).
haproxy_bin() { command -v haproxy 2>/dev/null || { [ -x /usr/sbin/haproxy ] && echo /usr/sbin/haproxy; }; }
if [ -z "$(haproxy_bin)" ]; then
  say "installing haproxy"
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y haproxy || { apt-get update && apt-get install -y haproxy; } \
    || die "could not install haproxy with apt-get (are you root?)"
fi
HAPROXY_BIN=$(haproxy_bin)
[ -n "$HAPROXY_BIN" ] || die "haproxy not found after installing it"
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
  # A disowned peer (the nodes) cannot be waited for: poll until it is gone (10 s, then SIGKILL).
  local i
  for pid in "${PIDS[@]}"; do
    wait "$pid" 2>/dev/null && continue
    for i in $(seq 1 200); do kill -0 "$pid" 2>/dev/null || break; sleep 0.05; done
    kill -KILL "$pid" 2>/dev/null || true
  done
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

# ---- throwaway TLS certificates ------------------------------------------------------------------------------
# RSA 2048 throughout (what a clinic's CA most likely issues; Mono's PKCS#12 reader handles RSA keys), valid for
# 2 days. The PKCS#12 files use 3DES and a SHA-1 MAC: Mono cannot read OpenSSL 3's default (AES-256, PBKDF2);
# client-aes.pfx is that default, for the test of the error message.
TLS=$TMP/tls
mkdir -p "$TLS"
PFX_PASS=iart-test-pass
cat >"$TLS/ext.cnf" <<'EXT'
[server]
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=DNS:localhost,IP:127.0.0.1
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid
[server_noaki]
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=DNS:localhost,IP:127.0.0.1
[client]
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=clientAuth
subjectKeyIdentifier=hash
authorityKeyIdentifier=keyid
EXT
ossl() { openssl "$@" >>"$TLS/openssl.log" 2>&1 || die "openssl $1 failed: $(tail -n 5 "$TLS/openssl.log")"; }
mk_ca() { # name subject
  ossl req -x509 -newkey rsa:2048 -nodes -keyout "$TLS/$1.key" -out "$TLS/$1.pem" -days 2 -subj "/CN=$2" \
    -addext basicConstraints=critical,CA:TRUE -addext keyUsage=critical,keyCertSign,cRLSign
}
mk_leaf() { # name subject ca extensions-section
  ossl req -newkey rsa:2048 -nodes -keyout "$TLS/$1.key" -out "$TLS/$1.csr" -subj "/CN=$2"
  ossl x509 -req -in "$TLS/$1.csr" -CA "$TLS/$3.pem" -CAkey "$TLS/$3.key" -set_serial "0x$(openssl rand -hex 8)" \
    -days 2 -extfile "$TLS/ext.cnf" -extensions "$4" -out "$TLS/$1.pem"
}
mk_pfx() { # name out [more `openssl pkcs12` flags]
  local name=$1 out=$2
  shift 2
  ossl pkcs12 -export -in "$TLS/$name.pem" -inkey "$TLS/$name.key" -out "$TLS/$out" -passout "pass:$PFX_PASS" "$@"
}
MONO_PFX_FLAGS=(-keypbe PBE-SHA1-3DES -certpbe PBE-SHA1-3DES -macalg sha1)
mk_ca ca "iART test CA"
mk_ca other-ca "unrelated CA"
mk_ca client-ca "iART test client CA"
mk_ca impostor-ca "iART test CA" # the test CA's name with another key
mk_leaf server localhost ca server
mk_leaf impostor-server localhost impostor-ca server_noaki
mk_leaf client unity-test-client client-ca client
mk_leaf other-client unity-other-client other-ca client
mk_pfx client client.pfx "${MONO_PFX_FLAGS[@]}"
mk_pfx other-client other-client.pfx "${MONO_PFX_FLAGS[@]}"
mk_pfx client client-aes.pfx
ossl req -x509 -newkey rsa:2048 -nodes -keyout "$TLS/wildcard.key" -out "$TLS/wildcard.pem" -days 2 -subj "/CN=wildcard" \
  -addext "subjectAltName=DNS:*.iart.test"
ossl req -x509 -newkey rsa:2048 -nodes -keyout "$TLS/cn-only.key" -out "$TLS/cn-only.pem" -days 2 -subj "/CN=localhost"
say "TLS test certificates in $TLS ($(openssl version | cut -d' ' -f1-2))"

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

# Two TLS servers: a certificate for localhost / 127.0.0.1 from the test CA; the second one also requires a
# client certificate from the client CA (mutual TLS).
TLS_PORT=$(free_port)
while [ "$TLS_PORT" = "$SERVER_PORT" ]; do TLS_PORT=$(free_port); done
RUST_LOG=${RUST_LOG:-warn} "$IART_BIN" serve --addr "127.0.0.1:$TLS_PORT" --models "$TMP/models" --data "$TMP/data" \
  --tls-cert "$TLS/server.pem" --tls-key "$TLS/server.key" >"$TMP/serve-tls.log" 2>&1 &
PIDS+=($!)
wait_port "$TLS_PORT" "${PIDS[-1]}" "iart serve --tls-cert"

MTLS_PORT=$(free_port)
while [ "$MTLS_PORT" = "$SERVER_PORT" ] || [ "$MTLS_PORT" = "$TLS_PORT" ]; do MTLS_PORT=$(free_port); done
RUST_LOG=${RUST_LOG:-warn} "$IART_BIN" serve --addr "127.0.0.1:$MTLS_PORT" --models "$TMP/models" --data "$TMP/data" \
  --tls-cert "$TLS/server.pem" --tls-key "$TLS/server.key" --tls-client-ca "$TLS/client-ca.pem" >"$TMP/serve-mtls.log" 2>&1 &
PIDS+=($!)
wait_port "$MTLS_PORT" "${PIDS[-1]}" "iart serve --tls-client-ca"

BRIDGE_PORT=$(free_port)
while [ "$BRIDGE_PORT" = "$SERVER_PORT" ] || [ "$BRIDGE_PORT" = "$TLS_PORT" ] || [ "$BRIDGE_PORT" = "$MTLS_PORT" ]; do
  BRIDGE_PORT=$(free_port)
done
IART_BRIDGE_ARGS=${IART_BRIDGE_ARGS:---device sim}
# shellcheck disable=SC2086
RUST_LOG=${RUST_LOG:-warn} "$IART_BRIDGE_BIN" --addr "127.0.0.1:$BRIDGE_PORT" $IART_BRIDGE_ARGS >"$TMP/bridge.log" 2>&1 &
PIDS+=($!)
wait_port "$BRIDGE_PORT" "${PIDS[-1]}" "iart-bridge"
say "iart serve on 127.0.0.1:$SERVER_PORT (TLS :$TLS_PORT, mutual TLS :$MTLS_PORT), iart-bridge on 127.0.0.1:$BRIDGE_PORT"

# ---- two nodes behind HAProxy (issue 14) ---------------------------------------------------------------------
# Two plaintext `iart serve` sharing the models dir, each with its own data dir, and HAProxy in TCP mode in
# front of them with the config of tests/server/two_nodes.rs. A test kills a node (its PID is exported) and
# restarts it on the same port and data dir (the restart marks the killed recording "crashed").
used_port() { # port: taken by a peer started above?
  local p
  for p in "$SERVER_PORT" "$TLS_PORT" "$MTLS_PORT" "$BRIDGE_PORT" "${NODE_PORTS[@]}"; do [ "$1" = "$p" ] && return 0; done
  return 1
}
NODE_PORTS=()
NODE_PIDS=()
for i in 0 1; do
  port=$(free_port)
  while used_port "$port"; do port=$(free_port); done
  mkdir -p "$TMP/data-node$i"
  RUST_LOG=${RUST_LOG:-warn} "$IART_BIN" serve --addr "127.0.0.1:$port" --models "$TMP/models" --data "$TMP/data-node$i" \
    >"$TMP/serve-node$i.log" 2>&1 &
  PIDS+=($!)
  NODE_PORTS+=("$port")
  NODE_PIDS+=($!)
  disown "$!" # the test SIGKILLs a node: no "Killed" job report from bash for it
  wait_port "$port" "$!" "iart serve (node $i)"
done
BALANCER_PORT=$(free_port)
while used_port "$BALANCER_PORT"; do BALANCER_PORT=$(free_port); done
cat >"$TMP/haproxy.cfg" <<CFG
global
  maxconn 1000
  log stderr format raw local0 info
defaults
  mode tcp
  log global
  option tcplog
  timeout connect 500ms
  timeout client 30s
  timeout server 30s
  retries 3
  option redispatch
frontend assist
  bind 127.0.0.1:$BALANCER_PORT
  default_backend nodes
backend nodes
  balance leastconn
  server node0 127.0.0.1:${NODE_PORTS[0]} check inter 200ms fall 2 rise 2
  server node1 127.0.0.1:${NODE_PORTS[1]} check inter 200ms fall 2 rise 2
CFG
"$HAPROXY_BIN" -c -f "$TMP/haproxy.cfg" >"$TMP/haproxy-check.txt" 2>&1 \
  || die "haproxy rejects $TMP/haproxy.cfg: $(cat "$TMP/haproxy-check.txt")"
"$HAPROXY_BIN" -db -f "$TMP/haproxy.cfg" >"$TMP/haproxy.log" 2>&1 &
PIDS+=($!)
wait_port "$BALANCER_PORT" "$!" "haproxy"
say "haproxy on 127.0.0.1:$BALANCER_PORT -> nodes 127.0.0.1:${NODE_PORTS[0]} (pid ${NODE_PIDS[0]}), 127.0.0.1:${NODE_PORTS[1]} (pid ${NODE_PIDS[1]})"

export IART_SERVER_ADDR=127.0.0.1:$SERVER_PORT
export IART_BRIDGE_ADDR=127.0.0.1:$BRIDGE_PORT
export IART_BIN IART_BRIDGE_BIN IART_BRIDGE_ARGS
export IART_MODELS_DIR=$TMP/models
export IART_TEST_WINDOW=$TEST_WINDOW
export IART_DATA_DIR=$TMP/data
export IART_VECTORS_DIR=$ROOT/protocol/vectors
export IART_BALANCER_ADDR=127.0.0.1:$BALANCER_PORT
export IART_NODE0_ADDR=127.0.0.1:${NODE_PORTS[0]} IART_NODE1_ADDR=127.0.0.1:${NODE_PORTS[1]}
export IART_NODE0_PID=${NODE_PIDS[0]} IART_NODE1_PID=${NODE_PIDS[1]}
export IART_NODE0_DATA_DIR=$TMP/data-node0 IART_NODE1_DATA_DIR=$TMP/data-node1
export IART_TEST_LOG_DIR=$TMP # a test's own peers log here too, so the failure dump shows them
export IART_TLS_SERVER_ADDR=127.0.0.1:$TLS_PORT
export IART_MTLS_SERVER_ADDR=127.0.0.1:$MTLS_PORT
export IART_TLS_CA=$TLS/ca.pem
export IART_TLS_OTHER_CA=$TLS/other-ca.pem
export IART_TLS_SERVER_CERT=$TLS/server.pem
export IART_TLS_SERVER_KEY=$TLS/server.key
export IART_TLS_IMPOSTOR_CERT=$TLS/impostor-server.pem
export IART_TLS_IMPOSTOR_KEY=$TLS/impostor-server.key
export IART_TLS_CLIENT_PFX=$TLS/client.pfx
export IART_TLS_CLIENT_PFX_AES=$TLS/client-aes.pfx
export IART_TLS_OTHER_CLIENT_PFX=$TLS/other-client.pfx
export IART_TLS_CLIENT_PFX_PASSWORD=$PFX_PASS
export IART_TLS_WILDCARD_CERT=$TLS/wildcard.pem
export IART_TLS_CN_ONLY_CERT=$TLS/cn-only.pem
export IART_TLS_REPORT=$TMP/tls-report.txt
export IART_REQUIRE_INTEGRATION=1
export IART_REQUIRE_VECTORS=1
export RUST_LOG=${RUST_LOG:-warn}

say "nunit-console"
cd "$BUILD"
rc=0
nunit-console -nologo -labels Iart.Client.Tests.dll -xml="$BUILD/TestResult.xml" || rc=$?
if [ -s "$IART_TLS_REPORT" ]; then say "TLS: $(cat "$IART_TLS_REPORT")"; fi
exit "$rc"
