#!/usr/bin/env bash
# Rebuilds models/default.onnx from simulated demonstrations, reproducibly (fixed seeds throughout).
#
#   scripts/make_default_model.sh [OUT_DIR]      (default OUT_DIR: target/default-model)
#
# 1. Simulates one demonstration per preset subject (1..9) with the `history` therapist on the training
#    curves helix, figure8, trefoil, circle, spiral (in rotation), DEMO_SECONDS each, seed 100 + subject.
# 2. Simulates the domain-randomised world's demonstrations for FAMILY_SEEDS (101-112: five therapist
#    families each, 120 s; `iart experiment generalise --seeds ...`, whose evaluation seeds are 1-5, and
#    whose selection seeds are 11-13), so the default model stands for many therapists, not one.
# 3. Trains with `iart train`'s default (the generalise preset: a committee of five 16-unit LSTMs on
#    e, v, is_track, one per fold of the demonstrations' trials, early-stopped on held-out trials and
#    folded into one graph), seed 42, into models/default.onnx (+ models/default.loss.png).
# 3b. DAgger rounds (ROUNDS, default 3): the model decides in closed loop for each development subject
#    (`iart simulate --model`, seed 300 + 10 round + subject, the history and too-often therapists in
#    shadow), the rollouts join the training data and the model is trained again.
# 4. Simulates held-out recordings on curves never trained on (sinusoid, square, zigzag, line; seed
#    200 + subject) and evaluates the model on them with both baselines fitted on the training data,
#    writing OUT_DIR/eval.txt, OUT_DIR/eval.json and OUT_DIR/eval.png (the first two also copied to
#    models/default.eval.txt and models/default.eval.json).
#
# Environment: DEMO_SECONDS (60), TEST_SECONDS (60), ROUNDS (3), THREADS (all cores),
# FAMILY_SEEDS (101,102,...,112),
# IART (binary; default: built here with `cargo build --release`).
set -euo pipefail
cd "$(dirname "$0")/.."

OUT=${1:-target/default-model}
DEMO_SECONDS=${DEMO_SECONDS:-60}
TEST_SECONDS=${TEST_SECONDS:-60}
ROUNDS=${ROUNDS:-3}
FAMILY_SEEDS=${FAMILY_SEEDS:-101,102,103,104,105,106,107,108,109,110,111,112}
TRAIN_CURVES=(helix figure8 trefoil circle spiral)
TEST_CURVES=(sinusoid square zigzag line)

if [ -z "${IART:-}" ]; then
  cargo build --release --quiet --features ort --bin iart
  IART=target/release/iart
fi
THREAD_FLAG=()
if [ -n "${THREADS:-}" ]; then THREAD_FLAG=(--threads "$THREADS"); fi

mkdir -p "$OUT/demos" "$OUT/heldout" models
rm -f "$OUT"/demos/*.csv "$OUT"/demos/*.json "$OUT"/heldout/*.csv "$OUT"/heldout/*.json

train=()
heldout=()
for s in 1 2 3 4 5 6 7 8 9; do
  c=${TRAIN_CURVES[$(( (s - 1) % ${#TRAIN_CURVES[@]} ))]}
  f="$OUT/demos/s$s-$c.csv"
  "$IART" simulate --curve "$c" --subject "$s" --therapist history --seconds "$DEMO_SECONDS" \
    --seed $((100 + s)) --out "$f"
  train+=("$f")
  c=${TEST_CURVES[$(( (s - 1) % ${#TEST_CURVES[@]} ))]}
  f="$OUT/heldout/s$s-$c.csv"
  "$IART" simulate --curve "$c" --subject "$s" --therapist history --seconds "$TEST_SECONDS" \
    --seed $((200 + s)) --out "$f"
  heldout+=("$f")
done

rm -rf "$OUT/families"
"$IART" experiment generalise --seeds "$FAMILY_SEEDS" --out "$OUT/families" --no-plots "${THREAD_FLAG[@]}" \
  > "$OUT/families.txt"
train+=("$OUT"/families/*/demo.csv)

"$IART" train "${train[@]}" --out models/default.onnx --seed 42 "${THREAD_FLAG[@]}"

# DAgger with the simulated therapists as the experts: in each round the current model decides, in
# closed loop, for every development subject (with the history and the too-often therapist labelling in
# shadow), and the model is trained again on the demonstrations plus every rollout so far.
rm -rf "$OUT/rollouts"
mkdir -p "$OUT/rollouts"
for r in $(seq 1 "$ROUNDS"); do
  for s in 1 2 3 4 5 6 7 8 9; do
    c=${TRAIN_CURVES[$(( (s - 1) % ${#TRAIN_CURVES[@]} ))]}
    for th in history too-often; do
      f="$OUT/rollouts/r$r-s$s-$th-$c.csv"
      "$IART" simulate --model models/default.onnx --curve "$c" --subject "$s" --therapist "$th" \
        --seconds "$DEMO_SECONDS" --seed $((300 + 10 * r + s)) --out "$f"
      train+=("$f")
    done
  done
  "$IART" train "${train[@]}" --out models/default.onnx --seed 42 "${THREAD_FLAG[@]}"
done

"$IART" eval --model models/default.onnx "${heldout[@]}" --baselines --train "${train[@]}" \
  --plot "$OUT/eval.png" | tee "$OUT/eval.txt"
"$IART" eval --model models/default.onnx "${heldout[@]}" --baselines --train "${train[@]}" --json \
  > "$OUT/eval.json"

cp "$OUT/eval.txt" models/default.eval.txt
cp "$OUT/eval.json" models/default.eval.json

echo
echo "sha256:"
sha256sum models/default.onnx "${train[@]}" "${heldout[@]}" | tee "$OUT/sha256.txt"
ls -l models/default.onnx
