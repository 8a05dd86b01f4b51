#!/usr/bin/env bash
# A learner (PPO, or LEARNER=reinforce) trained on the baselines' own tuning score (docs/learners.md, "The score as the reward"):
# a cycle costs 1 (loss.step_cost=1) and a target loss about what the score charges for one
# (loss.failure_reward=-800; the score counts twice the step limit, 800 cycles on hard and
# 1000 on visp_random), on eq. 17's shaping; exploration std 0.3 at the start; FRAMES frames
# per run, ROBOTS robots per worker and STEPS steps per collector batch (the recipe's
# defaults); 5 seeds per scenario; then recipes/compare_learners.py into
# OUT/<scenario>/NAME/. ACTION=residual trains a correction of the scenario's tuned adaptive
# gain instead (env.action=residual, env.base the best_adaptive of
# docs/results/ladder/<scenario>/tuned.json: the policy starts as that controller).
#
#   scripts/score_reward.sh
#   ACTION=residual NAME=residual scripts/score_reward.sh
#   LEARNER=reinforce ACTION=residual SCALE=0 NAME=reinforce_residual scripts/score_reward.sh
#
# Environment overrides: PYTHON (python), LEARNER (ppo, or reinforce), SCENARIOS (hard visp_random), SEEDS (0,1,2,3,4),
# FRAMES (1000000), STD (0.3), ROBOTS (16), STEPS (64), RUNS (runs/score_reward/<time>), OUT (docs/learners),
# NAME (score_reward), ACTION (mix_gain, or residual), SCALE (10: eq. 17's R; 0: no shaping,
# the return is the score itself), FLUCTUATION (0: loss.w_fluctuation, the price of the
# velocity fluctuation in cycles per unit), BATCHED (0: one job per seed, a multirun; 1: the
# seeds side by side in one job, seeds=[SEEDS]), RAY_SWEEP (empty: on this machine; HEAD:PORT:
# every job on the Ray cluster at that address, the one job of BATCHED=1 too, as a sweep of one
# job; local: on a private Ray cluster of this machine's CPUs; scripts/sweep_setting.sh,
# docs/distributed.md "Sweeps on a cluster").
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
source scripts/sweep_setting.sh
python=${PYTHON:-python}
learner=${LEARNER:-ppo}
case "$learner" in
    ppo | reinforce) ;;
    *) echo "LEARNER=$learner: expected ppo or reinforce" >&2; exit 2 ;;
esac
scenarios=${SCENARIOS:-hard visp_random}
seeds=${SEEDS:-0,1,2,3,4}
frames=${FRAMES:-1000000}
std=${STD:-0.3}
robots=${ROBOTS:-16}
steps=${STEPS:-64}
per_epoch=$((2 * robots * steps))  # 2 workers
runs=${RUNS:-runs/score_reward/$(date +%Y%m%d-%H%M%S)}
out=${OUT:-docs/learners}
name=${NAME:-score_reward}
action=${ACTION:-mix_gain}
scale=${SCALE:-10}
fluctuation=${FLUCTUATION:-0}
case "${BATCHED:-0}" in
    0) seeding=("${multirun[@]}" "seed=$seeds") ;;
    1) seeding=("${one_job[@]}" "seeds=[$seeds]") ;;
    *) echo "BATCHED=$BATCHED: expected 0 or 1" >&2; exit 2 ;;
esac

for scenario in $scenarios; do
    tuned="docs/results/ladder/$scenario/tuned.json"
    base=""
    if [ "$action" = residual ]; then
        base=$("$python" -c 'import json, sys; print(json.load(open(sys.argv[1]))["best_adaptive"]["name"])' "$tuned")
    fi
    echo "== $scenario: $learner on the tuning score, action $action${base:+ around $base}, seeds $seeds =="
    "$python" "recipes/$learner.py" "${seeding[@]}" "env.scenario=$scenario" "eval.scenario=$scenario" \
        "env.action=$action" "env.base='$base'" env.observation=full loss.step_cost=1 loss.failure_reward=-800 \
        "loss.reward_scale=$scale" "loss.w_fluctuation=$fluctuation" "policy.std=$std" \
        "env.batch_size=$robots" "collector.steps_per_batch=$steps" \
        "collector.total_frames=$frames" "eval.every=$((frames / per_epoch / 10))" eval.episodes=10 \
        checkpoint.every=1000000 logger.backend=csv "checkpoint.dir=$runs/$scenario"
    echo "== $scenario: the comparison =="
    "$python" recipes/compare_learners.py "$runs/$scenario" \
        --tune-baselines "$tuned" --out "$out/$scenario/$name" --overwrite
done
echo "wrote $out/{$(echo "$scenarios" | tr ' ' ',')}/$name/ from the runs in $runs"
