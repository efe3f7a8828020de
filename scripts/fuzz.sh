#!/usr/bin/env bash
# The long fuzz run of the wire codec (issue 14): `protocol/fuzz`'s `decode` target under libFuzzer for
# RUNS inputs (default 10 million), seeded with every golden vector. Not part of CI (it needs nightly and
# takes minutes). Installs cargo-fuzz with `cargo install` when it is missing. Prints libFuzzer's final
# figures; exits non-zero if the target ever panics or fails an assertion (libFuzzer then writes the
# input to protocol/fuzz/artifacts/decode/).
#
#   scripts/fuzz.sh            # 10,000,000 inputs
#   RUNS=100000 scripts/fuzz.sh
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-10000000}

say() { printf '==> %s\n' "$*" >&2; }

rustup toolchain list | grep -q '^nightly' || {
  say "installing the nightly toolchain (cargo-fuzz needs it)"
  rustup toolchain install nightly --profile minimal
}
command -v cargo-fuzz >/dev/null 2>&1 || {
  say "cargo install cargo-fuzz"
  cargo install cargo-fuzz --locked
}

# Seed the corpus with every valid vector, one file each, behind one leading byte that picks the read
# size (the target's first byte): whole-frame reads (255 → 256 bytes) and 1-byte reads.
CORPUS=protocol/fuzz/corpus/decode
mkdir -p "$CORPUS"
python3 - "$CORPUS" <<'EOF'
import glob, json, os, sys
out = sys.argv[1]
n = 0
for f in sorted(glob.glob("protocol/vectors/*.json")):
    for v in json.load(open(f)):
        frame = bytes.fromhex(v["hex"])
        for lead in (255, 0):
            with open(os.path.join(out, f"vec-{v['name']}-{lead}"), "wb") as fh:
                fh.write(bytes([lead]) + frame)
            n += 1
print(f"{n} seed inputs in {out}", file=sys.stderr)
EOF

say "cargo +nightly fuzz run decode -- -runs=$RUNS  ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs))"
cd protocol/fuzz
start=$SECONDS
cargo +nightly fuzz run decode -- -runs="$RUNS" -print_final_stats=1 2>&1 | tee /tmp/iart-fuzz.log | grep -E '^(#[0-9]+ +DONE|Done|stat::|==[0-9]+== ERROR|SUMMARY)' || true
status=${PIPESTATUS[0]}
say "$RUNS inputs, exit status $status, $((SECONDS - start)) s (the build included); full log /tmp/iart-fuzz.log"
exit "$status"
