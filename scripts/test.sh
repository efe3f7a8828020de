#!/usr/bin/env bash
# The README's test command: formatting, lints, rustdoc, every Rust test on both inference backends, and the C# client
# tests against the real server and bridge. Installs what it needs (a Python venv with onnx/onnxruntime,
# haproxy, and mono/nunit with apt) when absent.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}

# Each step line carries the seconds since the start, so a run shows where the time goes.
step() { printf '\n==> [%4ds] %s\n' "$SECONDS" "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

step "python venv (onnx, onnxruntime) for the cross-checks and the ort backend"
ORT_DYLIB_PATH=$(scripts/pyenv.sh)
export ORT_DYLIB_PATH
echo "ORT_DYLIB_PATH=$ORT_DYLIB_PATH"

step "haproxy (the two-node test balances two servers with it)"
if ! command -v haproxy >/dev/null && [ ! -x /usr/sbin/haproxy ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get install -y haproxy || { apt-get update && apt-get install -y haproxy; } \
    || { echo "could not install haproxy with apt-get (are you root?)" >&2; exit 1; }
fi

step "cargo clippy"
cargo clippy --workspace --all-targets --features iart/ort -- -D warnings

step "cargo doc (a broken intra-doc link or stray HTML in a doc comment fails)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps

step "cargo test (tract and ort backends)"
cargo build -p fakehd
cargo test --workspace --features iart/ort

step "every benchmark once (criterion's test mode: a bench that no longer runs fails here)"
cargo test --workspace --features iart/ort --bench '*'

if [ -x scripts/test_unity.sh ]; then
  step "C# client tests (mono)"
  scripts/test_unity.sh
fi

step "all tests passed"
