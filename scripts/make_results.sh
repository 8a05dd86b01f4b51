#!/usr/bin/env bash
# Regenerate docs/results/ (tables, plots, MCAP rollouts) from one trained checkpoint, and
# print the tables.
#
#   scripts/make_results.sh CHECKPOINT
#
# 1. The paper's comparison, on paper and random: the learned policy, C-JM, D-JM and A-JM on
#    the same 50 seeded starts with the same noise (rendered features, 2 worker processes),
#    plus the oracle bound on the first 10 episodes (analytic, cached in ~/.cache/vbc-trl);
#    then the same methods and the sweep's families with analytic features, for the frontier.
# 2. The ladder of classical controllers, on paper, hard and visp_random (analytic): the fixed
#    Jacobians at the loop's gain, ViSP's tutorial gains, the constant and adaptive gains tuned
#    on training starts (docs/results/ladder/<scenario>/tuned.json, tuned anew), the oracle over
#    (x, lambda) schedules on the first 10 episodes, the floor, and the frontier.
# Each folder is replaced whole (--overwrite: the new set is written beside it and swapped in),
# the ladder's tuned.json tuned anew into it (--retune).
# Environment overrides: PYTHON (default: python, the active venv's), EPISODES (50), FEATURES
# (rendered, part 1), SEED (0), ORACLE_EPISODES (10), OUT (docs/results).
set -euo pipefail

if [[ $# -ne 1 ]]; then
    echo "usage: $0 CHECKPOINT" >&2
    exit 2
fi
checkpoint=$1
if [[ ! -e $checkpoint ]]; then
    echo "error: checkpoint $checkpoint does not exist" >&2
    exit 2
fi
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
python=${PYTHON:-python}
out=${OUT:-docs/results}

for scenario in paper random; do
    echo "== $scenario: rendered features, learned policy against C-JM, D-JM, A-JM, oracle bound =="
    "$python" recipes/evaluate.py \
        --checkpoint "$checkpoint" \
        --scenario "$scenario" \
        --episodes "${EPISODES:-50}" \
        --features "${FEATURES:-rendered}" \
        --seed "${SEED:-0}" \
        --oracle --oracle-episodes "${ORACLE_EPISODES:-10}" \
        --out "$out/$scenario" --overwrite
    echo
    echo "== $scenario: analytic features, with the constant-x sweep (Pareto frontier) =="
    "$python" recipes/evaluate.py \
        --checkpoint "$checkpoint" \
        --scenario "$scenario" \
        --episodes "${EPISODES:-50}" \
        --features analytic \
        --seed "${SEED:-0}" \
        --sweep --no-mcap \
        --out "$out/$scenario-sweep" --overwrite
    echo
done
ladder=c-jm,d-jm,a-jm,c-jm@0.5,c-jm@adaptive:4:0.4:30,c-jm@adaptive:4:0.4:30+seq:4
for scenario in paper hard visp_random; do
    echo "== ladder: $scenario, analytic =="
    "$python" recipes/evaluate.py \
        --scenario "$scenario" \
        --episodes "${EPISODES:-50}" \
        --features analytic \
        --seed "${SEED:-0}" \
        --policy "$ladder" \
        --tune-baselines "$out/ladder/$scenario/tuned.json" --retune \
        --floor --sweep \
        --oracle --oracle-episodes "${ORACLE_EPISODES:-10}" \
        --no-mcap \
        --out "$out/ladder/$scenario" --overwrite
    echo
done
echo "wrote $out/{paper,random}/, $out/{paper,random}-sweep/ and $out/ladder/{paper,hard,visp_random}/ (results.md, results.json, results.csv, episodes.csv, fig4, mix, pareto, rollout_*.mcap)"
