#!/usr/bin/env bash
# The soak run of the assist server (issue 14): SESSIONS sessions (default 500) at 30 Hz for SECONDS
# (default 600) on the shipped default model, client and server on this machine, release build. Samples
# the server's resident memory every 10 s into $OUT/rss.csv and prints it beside the load report, so a
# leak shows as memory that keeps climbing after the first minute. Not part of CI.
#
#   scripts/soak.sh                      # 500 sessions, 10 minutes
#   SESSIONS=100 SECONDS_=60 scripts/soak.sh
set -euo pipefail
cd "$(dirname "$0")/.."
SESSIONS=${SESSIONS:-500}
DURATION=${SECONDS_:-600}
OUT=${OUT:-$(mktemp -d "${TMPDIR:-/tmp}/iart-soak.XXXXXX")}
PORT=${PORT:-5655}

say() { printf '==> %s\n' "$*" >&2; }

say "cargo build --release --bin iart"
cargo build --release --bin iart
IART=target/release/iart

mkdir -p "$OUT/data"
say "iart serve on 127.0.0.1:$PORT, data in $OUT/data ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores)"
RUST_LOG=warn "$IART" serve --addr "127.0.0.1:$PORT" --models models --data "$OUT/data" \
  --max-sessions $((SESSIONS + 10)) --idle-timeout 30s >"$OUT/serve.log" 2>&1 &
SERVER=$!
trap 'kill $SERVER 2>/dev/null || true; wait $SERVER 2>/dev/null || true' EXIT
for _ in $(seq 50); do
  (exec 3<>"/dev/tcp/127.0.0.1/$PORT") 2>/dev/null && break
  sleep 0.1
done

rss_kib() { awk '/^VmRSS:/ {print $2}' "/proc/$SERVER/status"; }
echo "t_s,rss_kib" >"$OUT/rss.csv"
(
  t=0
  while kill -0 "$SERVER" 2>/dev/null && [ "$t" -le $((DURATION + 20)) ]; do
    echo "$t,$(rss_kib)" >>"$OUT/rss.csv"
    sleep 10
    t=$((t + 10))
  done
) &
SAMPLER=$!

say "iart harness load --sessions $SESSIONS --rate 30 --seconds $DURATION"
"$IART" harness load --addr "127.0.0.1:$PORT" --sessions "$SESSIONS" --rate 30 --seconds "$DURATION" \
  --server-pid "$SERVER" | tee "$OUT/load.txt"
kill "$SAMPLER" 2>/dev/null || true
wait "$SAMPLER" 2>/dev/null || true
echo "$((DURATION + 10)),$(rss_kib)" >>"$OUT/rss.csv"

say "server resident memory (KiB) every 10 s: $OUT/rss.csv"
python3 - "$OUT/rss.csv" "$DURATION" <<'EOF'
import csv, sys
rows = [(int(r["t_s"]), int(r["rss_kib"])) for r in csv.DictReader(open(sys.argv[1])) if r["rss_kib"]]
dur = int(sys.argv[2])
warm = [kib for t, kib in rows if 60 <= t <= dur]
print(" ".join(f"{t}s:{kib // 1024}M" for t, kib in rows))
if len(warm) >= 2:
    first, last, peak = warm[0], warm[-1], max(warm)
    print(f"after the first minute: {first / 1024:.1f} MiB -> {last / 1024:.1f} MiB "
          f"({(last - first) / 1024:+.1f} MiB), peak {peak / 1024:.1f} MiB")
EOF
say "recordings: $(find "$OUT/data" -name '*.csv' | wc -l) CSVs in $OUT/data"
