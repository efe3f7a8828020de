#!/usr/bin/env bash
# Times one training configuration (3,600 synthetic windows x 30 x 7, batch 32, LSTM 100, MSE, Adam) in iART
# (`iart train --bench-epochs`, release build) and in PyTorch (scripts/bench_train_torch.py), both on the
# same number of threads, and prints both seconds-per-epoch medians and the ratio iart / torch.
#
#   scripts/compare_train.sh [EPOCHS (default 5)] [THREADS (default 2)]
#
# PyTorch comes from $TORCH_PY (default: .venv-torch/bin/python in the repo; create it with
# `python3 -m venv .venv-torch && .venv-torch/bin/pip install torch`). Without it only iART is timed.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
EPOCHS="${1:-5}"
THREADS="${2:-2}"
TORCH_PY="${TORCH_PY:-$REPO/.venv-torch/bin/python}"

cd "$REPO"
cargo build --release --quiet --features ort --bin iart
IART_LINE="$(target/release/iart train --preset paper --bench-epochs "$EPOCHS" --threads "$THREADS" --quiet)"
echo "$IART_LINE"
iart_s="$(sed -n 's/.* s_per_epoch=\([0-9.]*\).*/\1/p' <<<"$IART_LINE")"

if [ -x "$TORCH_PY" ] && "$TORCH_PY" -c 'import torch' 2>/dev/null; then
    TORCH_LINE="$("$TORCH_PY" scripts/bench_train_torch.py --epochs "$EPOCHS" --threads "$THREADS")"
    echo "$TORCH_LINE"
    torch_s="$(sed -n 's/.* s_per_epoch=\([0-9.]*\).*/\1/p' <<<"$TORCH_LINE")"
    python3 -c "import sys; a, t = float(sys.argv[1]), float(sys.argv[2]); print(f'iart {a:.4f} s/epoch, torch {t:.4f} s/epoch, ratio iart/torch = {a / t:.3f}')" "$iart_s" "$torch_s"
else
    echo "torch not available at $TORCH_PY: timed iart only ($iart_s s/epoch)"
fi
