#!/usr/bin/env bash
# Train DSPG, REINFORCE and PPO on the gain-scheduling tasks over seeds, and compare them with
# the tuned adaptive gain and the per-episode oracle (docs/learners.md).
#
#   scripts/compare_learners.sh
#
# For each scenario: each learner's recipe as a Hydra multirun over the seeds, on the same
# task (env.action=mix_gain, env.observation=full), the same reward (eq. 17 with a failure
# reward of FAILURE) and about the same budget of frames (REINFORCE and PPO run
# collector.total_frames=FRAMES; DSPG, whose epochs hold whole episodes, runs FRAMES over
# DSPG_FRAMES_PER_EPOCH epochs, as measured on each scenario: 16 episodes of about 300 cycles
# on hard, of about 75 on visp_random); each evaluates itself every tenth of its run for the
# curves. The collector sizes are the ones the published comparison ran with, set here so
# that it does not move with the recipes' defaults: DSPG 8 robots per worker and 96 steps per
# batch, REINFORCE and PPO 16 robots and 64 steps (2,048 frames an epoch), PPO's minibatches
# 512 frames.
# The learners of PRICED are trained a second time with loss.step_cost=STEP_COST (a cost per
# cycle, so that the return counts cycles): another arm of the comparison. Then
# recipes/compare_learners.py on all the scenario's runs, with the tuned baselines of
# docs/results/ladder/<scenario>/tuned.json, into OUT/<scenario>/.
#
# Environment overrides: PYTHON (python), SCENARIOS (hard visp_random), LEARNERS
# (dspg reinforce ppo), PRICED (ppo), STEP_COST (1.0), SEEDS (0,1,2,3,4), FRAMES (500000),
# FAILURE (-100), DSPG_FRAMES_PER_EPOCH (4800 on hard, 1200 on visp_random, else 4800),
# RUNS (runs/learners/<time>), OUT (docs/learners), RAY_SWEEP (empty: each seed sweep's jobs
# one after the other on this machine; HEAD:PORT: every job on the Ray cluster at that address;
# local: on a private Ray cluster of this machine's CPUs; scripts/sweep_setting.sh,
# docs/distributed.md "Sweeps on a cluster").
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
source scripts/sweep_setting.sh
python=${PYTHON:-python}
scenarios=${SCENARIOS:-hard visp_random}
learners=${LEARNERS:-dspg reinforce ppo}
priced=${PRICED:-ppo}
step_cost=${STEP_COST:-1.0}
seeds=${SEEDS:-0,1,2,3,4}
frames=${FRAMES:-500000}
failure=${FAILURE:--100}
runs=${RUNS:-runs/learners/$(date +%Y%m%d-%H%M%S)}
out=${OUT:-docs/learners}

task=(env.action=mix_gain env.observation=full "loss.failure_reward=$failure" eval.episodes=10
      logger.backend=csv)
train() {  # train SCENARIO LEARNER FOLDER [OVERRIDE...]: the learner's seed sweep
    local scenario=$1 learner=$2 folder=$3 length epochs per_epoch dspg_frames
    shift 3
    if [[ $learner == dspg ]]; then
        [[ $scenario == visp_random ]] && dspg_frames=1200 || dspg_frames=4800
        dspg_frames=${DSPG_FRAMES_PER_EPOCH:-$dspg_frames}
        epochs=$((frames / dspg_frames))
        length=(optim.epochs=$epochs eval.every=$((epochs / 10)) checkpoint.every=$epochs
                env.batch_size=8 collector.steps_per_batch=96)
    else
        per_epoch=$((2 * 16 * 64))  # 2 workers x 16 robots x 64 steps per batch
        length=(collector.total_frames=$frames eval.every=$((frames / per_epoch / 10))
                checkpoint.every=1000000 env.batch_size=16 collector.steps_per_batch=64)
        [[ $learner == ppo ]] && length+=(loss.mini_batch_size=512)
    fi
    echo "== $scenario: $folder, seeds $seeds =="
    "$python" "recipes/$learner.py" "${multirun[@]}" "seed=$seeds" "env.scenario=$scenario" "eval.scenario=$scenario" \
        "${task[@]}" "${length[@]}" "checkpoint.dir=$runs/$scenario/$folder" "$@"
}

for scenario in $scenarios; do
    for learner in $learners; do
        train "$scenario" "$learner" "$learner"
    done
    for learner in $priced; do
        train "$scenario" "$learner" "${learner}_step_cost" "loss.step_cost=$step_cost"
    done
    echo "== $scenario: the comparison =="
    "$python" recipes/compare_learners.py "$runs/$scenario" \
        --tune-baselines "docs/results/ladder/$scenario/tuned.json" --out "$out/$scenario" --overwrite
done
echo "wrote $out/{$(echo "$scenarios" | tr ' ' ',')}/ (results.md, results.json, curves.png) from the runs in $runs"
