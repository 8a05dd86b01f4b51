#!/usr/bin/env bash
# Smoke test of the training pipeline: a few DSPG epochs with 2 collector workers, a
# checkpoint under OUT_DIR, then recipes/evaluate.py on that checkpoint (analytic features,
# plus one short rendered run). Uses `python` from PATH (the CI venv). Under 3 minutes.
#
#   ci/smoke_train.sh OUT_DIR
#
# Set SMOKE_RENDERED=0 to skip the rendered evaluation.
set -euo pipefail

if [[ $# -ne 1 ]]; then
  echo "usage: $0 OUT_DIR" >&2
  exit 2
fi
OUT_DIR=$(mkdir -p "$1" && cd "$1" && pwd)
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
SECONDS=0
step() { printf '\n=== [%3ds] %s\n' "$SECONDS" "$*"; }
trap 'echo "smoke_train: FAILED after ${SECONDS}s (line $LINENO)" >&2' ERR

EPOCHS=3
step "train: $EPOCHS epochs, 2 workers -> $OUT_DIR/runs"
python recipes/dspg.py \
  seed=0 optim.epochs=$EPOCHS checkpoint.every=2 checkpoint.dir="$OUT_DIR/runs" \
  collector.num_workers=2 env.batch_size=4 collector.episodes_per_epoch=4 \
  env.features=analytic eval.every=$EPOCHS eval.episodes=2 eval.features=analytic \
  logger.backend=csv 2>&1 | tee "$OUT_DIR/train.log"

CKPT=$(sed -n 's/^final checkpoint: //p' "$OUT_DIR/train.log" | tail -n 1)
if [[ -z "$CKPT" || ! -f "$CKPT" ]]; then
  echo "smoke_train: no final checkpoint reported in $OUT_DIR/train.log" >&2
  exit 1
fi
RUN_DIR=$(dirname "$(dirname "$CKPT")")
step "check the run directory $RUN_DIR"
for f in .hydra/config.yaml learning_curve.png logs/scalars/train/return.csv \
         logs/scalars/eval/cycles_mean.csv checkpoints/epoch_000002.ckpt; do
  if [[ ! -s "$RUN_DIR/$f" ]]; then
    echo "smoke_train: missing $RUN_DIR/$f" >&2
    exit 1
  fi
done

step "evaluate (analytic, 5 episodes)"
python recipes/evaluate.py --checkpoint "$CKPT" --episodes 5 --features analytic \
  --json "$OUT_DIR/eval_analytic.json" --out "$OUT_DIR/eval" | tee "$OUT_DIR/eval_analytic.log"

if [[ "${SMOKE_RENDERED:-1}" != 0 ]]; then
  step "evaluate (rendered, 2 episodes, checkpoint only)"
  python recipes/evaluate.py --checkpoint "$CKPT" --policy "" --episodes 2 --features rendered \
    --json "$OUT_DIR/eval_rendered.json" --out "$OUT_DIR/eval_rendered" --no-mcap \
    | tee "$OUT_DIR/eval_rendered.log"
fi

step "check the checkpoint and the evaluation outputs"
python - "$CKPT" "$EPOCHS" "$OUT_DIR" <<'PY'
import json
import sys
from pathlib import Path

from vbc_trl.rl.checkpoint import read_checkpoint

info = read_checkpoint(sys.argv[1])
assert info["progress"]["epoch"] == int(sys.argv[2]), info["progress"]
assert info["config"]["collector"]["num_workers"] == 2, info["config"]["collector"]
assert "eval/cycles_mean" in info["metrics"], info["metrics"]
print(f"checkpoint ok: epoch {info['progress']['epoch']}, frames {info['progress']['frames']}")

out = Path(sys.argv[3])
for name in ("eval_analytic.json", "eval_rendered.json"):
    path = out / name
    if name == "eval_rendered.json" and not path.exists():
        continue
    names = [m["method"] for m in json.loads(path.read_text())["methods"]]
    assert "VBC-DSPG" in names, (name, names)
    print(f"{name}: {', '.join(names)}")
PY
for f in results.json results.md fig4.png mix.png rollout_VBC-DSPG.mcap; do
  if [[ ! -s "$OUT_DIR/eval/$f" ]]; then
    echo "smoke_train: evaluate.py --out wrote no $f under $OUT_DIR/eval" >&2
    exit 1
  fi
done

step "smoke_train: OK"
