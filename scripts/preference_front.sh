#!/usr/bin/env bash
# Train one preference-conditioned PPO policy per scenario and trace its cycles-vs-fluctuation
# front against the classical families of the scenario's ladder (docs/learners.md).
#
#   scripts/preference_front.sh
#
# For each scenario: recipes/ppo.py on the task of scripts/compare_learners.sh with
# env.observation=preference and the fluctuation weight drawn per episode from [0, W_MAX]
# (FRAMES frames, seed SEED; 16 robots per worker, 64 steps per batch and minibatches of 512
# frames, the sizes of that comparison), then recipes/preference_front.py on its final
# checkpoint at the weights WEIGHTS, on the held-out starts of
# docs/results/ladder/<scenario>/results.json, into OUT/<scenario>/preference/.
#
# Environment overrides: PYTHON (python), SCENARIOS (hard visp_random), SEED (0),
# FRAMES (500000), FAILURE (-100), STEP_COST (1.0), W_MAX (20), WEIGHTS (0,2,5,10,20),
# RUNS (runs/preference/<time>), OUT (docs/learners), RAY_SWEEP (empty: the run on this machine;
# HEAD:PORT: on the Ray cluster at that address, as a sweep of one job; local: on a private Ray
# cluster of this machine's CPUs; scripts/sweep_setting.sh, docs/distributed.md "Sweeps on a
# cluster").
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
source scripts/sweep_setting.sh
python=${PYTHON:-python}
scenarios=${SCENARIOS:-hard visp_random}
seed=${SEED:-0}
frames=${FRAMES:-500000}
failure=${FAILURE:--100}
step_cost=${STEP_COST:-1.0}
w_max=${W_MAX:-20}
weights=${WEIGHTS:-0,2,5,10,20}
runs=${RUNS:-runs/preference/$(date +%Y%m%d-%H%M%S)}
out=${OUT:-docs/learners}

for scenario in $scenarios; do
    echo "== $scenario: PPO conditioned on the fluctuation weight, seed $seed =="
    "$python" recipes/ppo.py "${one_job[@]}" "seed=$seed" "env.scenario=$scenario" "eval.scenario=$scenario" \
        env.action=mix_gain env.observation=preference "loss.failure_reward=$failure" \
        "loss.step_cost=$step_cost" loss.w_fluctuation=0 "loss.w_fluctuation_max=$w_max" \
        "collector.total_frames=$frames" env.batch_size=16 collector.steps_per_batch=64 loss.mini_batch_size=512 \
        eval.every=0 checkpoint.every=1000000 logger.backend=csv "checkpoint.dir=$runs/$scenario"
    checkpoint=$(find "$runs/$scenario" -path "*/checkpoints/epoch_*.ckpt" | sort | tail -n 1)
    echo "== $scenario: its front =="
    "$python" recipes/preference_front.py "$checkpoint" --ladder "docs/results/ladder/$scenario/results.json" \
        --weights "$weights" --out "$out/$scenario/preference" --overwrite
done
echo "wrote $out/{$(echo "$scenarios" | tr ' ' ',')}/preference/ from the runs in $runs"
