#!/usr/bin/env bash
# Smoke test of the training pipeline: each recipe (DSPG, REINFORCE, PPO) for a few epochs
# with 2 collector workers, its checkpoints under OUT_DIR/<learner>/, then recipes/evaluate.py
# on each final checkpoint (analytic features, plus one short rendered run of DSPG's); then a
# PPO job of two seeds, each seed's run directory evaluated with --run. Uses `python` from
# PATH (the CI venv). Under 4 minutes.
#
#   ci/smoke_train.sh OUT_DIR
#
# Set SMOKE_RENDERED=0 to skip the rendered evaluation.
set -euo pipefail
# shellcheck source=ci/smoke_common.sh
. "$(dirname "${BASH_SOURCE[0]}")/smoke_common.sh" smoke_train "$@"
cd "$ROOT"

EPOCHS=3
step "train DSPG: $EPOCHS epochs, 2 workers -> $OUT_DIR/dspg"
python recipes/dspg.py \
  seed=0 optim.epochs=$EPOCHS checkpoint.every=2 checkpoint.dir="$OUT_DIR/dspg" \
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
  --json "$OUT_DIR/eval_analytic.json" --overwrite --out "$OUT_DIR/eval" | tee "$OUT_DIR/eval_analytic.log"

if [[ "${SMOKE_RENDERED:-1}" != 0 ]]; then
  step "evaluate (rendered, 2 episodes, checkpoint only)"
  python recipes/evaluate.py --checkpoint "$CKPT" --policy "" --episodes 2 --features rendered \
    --json "$OUT_DIR/eval_rendered.json" --overwrite --out "$OUT_DIR/eval_rendered" --no-mcap \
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

for learner in reinforce ppo; do
  step "train $learner: $EPOCHS epochs, 2 workers -> $OUT_DIR/$learner"
  python "recipes/$learner.py" \
    seed=0 collector.total_frames=$((EPOCHS * 2 * 4 * 16)) collector.num_workers=2 env.batch_size=4 \
    collector.steps_per_batch=16 checkpoint.every=2 checkpoint.dir="$OUT_DIR/$learner" \
    eval.every=$EPOCHS eval.episodes=2 logger.backend=csv 2>&1 | tee "$OUT_DIR/train_$learner.log"
  CKPT=$(sed -n 's/^final checkpoint: //p' "$OUT_DIR/train_$learner.log" | tail -n 1)
  if [[ -z "$CKPT" || ! -f "$CKPT" || "$CKPT" != "$OUT_DIR/$learner/"* ]]; then
    echo "smoke_train: no final $learner checkpoint under $OUT_DIR/$learner" >&2
    exit 1
  fi
  step "evaluate the $learner checkpoint (analytic, 3 episodes of hard)"
  python recipes/evaluate.py --checkpoint "$CKPT" --scenario hard --episodes 3 --features analytic \
    --policy c-jm@1.3 --json "$OUT_DIR/eval_$learner.json" | tee "$OUT_DIR/eval_$learner.log"
  python - "$CKPT" "$learner" "$OUT_DIR/eval_$learner.json" "$EPOCHS" <<'PY'
import json
import sys

from vbc_trl.store.options import LEARNER_NAMES
from vbc_trl.rl.checkpoint import read_checkpoint

info = read_checkpoint(sys.argv[1])
assert info["env"]["learner"] == sys.argv[2], info["env"]
assert info["progress"]["epoch"] == int(sys.argv[4]), info["progress"]
assert "eval/cycles_mean" in info["metrics"], info["metrics"]
names = [m["method"] for m in json.loads(open(sys.argv[3]).read())["methods"]]
assert names[0] == LEARNER_NAMES[sys.argv[2]], names
print(f"{sys.argv[2]} checkpoint ok: epoch {info['progress']['epoch']}, evaluated as {names[0]}")
PY
done

step "train ppo, two seeds in one job: $EPOCHS epochs, 2 workers -> $OUT_DIR/ppo_seeds"
python recipes/ppo.py \
  seeds=[0,1] collector.total_frames=$((EPOCHS * 2 * 4 * 16)) collector.num_workers=2 env.batch_size=4 \
  collector.steps_per_batch=16 checkpoint.every=2 checkpoint.dir="$OUT_DIR/ppo_seeds" \
  eval.every=0 logger.backend=csv 2>&1 | tee "$OUT_DIR/train_ppo_seeds.log"
mapfile -t FINALS < <(sed -n 's/^final checkpoint: //p' "$OUT_DIR/train_ppo_seeds.log")
if [[ ${#FINALS[@]} -ne 2 ]]; then
  echo "smoke_train: the two-seed job reported ${#FINALS[@]} final checkpoints, not 2" >&2
  exit 1
fi
for seed in 0 1; do
  SEED_DIR=$(dirname "$(dirname "${FINALS[$seed]}")")
  if [[ "$SEED_DIR" != "$OUT_DIR"/ppo_seeds/ppo_hard_seeds0-1_*/seed$seed ]]; then
    echo "smoke_train: seed $seed's run directory is $SEED_DIR" >&2
    exit 1
  fi
  step "evaluate seed $seed's run with --run (analytic, 3 episodes)"
  python recipes/evaluate.py --run "$SEED_DIR" --episodes 3 --policy "" \
    --json "$OUT_DIR/eval_ppo_seed$seed.json" | tee "$OUT_DIR/eval_ppo_seed$seed.log"
  python - "$SEED_DIR" "$seed" "$OUT_DIR/eval_ppo_seed$seed.json" "$EPOCHS" <<'PY'
import json
import sys
from pathlib import Path

from omegaconf import OmegaConf

from vbc_trl.evaluation.trained_run import final_checkpoint
from vbc_trl.rl.checkpoint import read_checkpoint

run_dir, seed = Path(sys.argv[1]), int(sys.argv[2])
config = OmegaConf.load(run_dir / ".hydra" / "config.yaml")
assert (config.seed, config.seeds) == (seed, None), (config.seed, config.seeds)
info = read_checkpoint(final_checkpoint(run_dir))
assert (info["config"]["seed"], info["progress"]["epoch"]) == (seed, int(sys.argv[4])), info["progress"]
for name in ("state.json", "learning_curve.png", "logs/scalars/train/return.csv"):
    assert (run_dir / name).stat().st_size > 0, name
assert json.loads((run_dir / "state.json").read_text())["state"] == "finished"
names = [m["method"] for m in json.loads(Path(sys.argv[3]).read_text())["methods"]]
print(f"seed {seed}: run ok, evaluated as {names[0]}")
PY
done

step "smoke_train: OK"
