# Sourced by the scripts that train (compare_learners.sh, score_reward.sh, preference_front.sh):
# where their training recipes run, from RAY_SWEEP (docs/distributed.md, "Sweeps on a cluster").
#
#   RAY_SWEEP empty or unset: on this machine, a sweep's jobs one after the other (-m) and a
#                             single run as a single run;
#   RAY_SWEEP=HEAD:PORT:      every job on the Ray cluster whose head is HEAD:PORT
#                             (hydra/launcher=ray_cluster hydra.launcher.address=HEAD:PORT);
#   RAY_SWEEP=local:          every job on a private Ray cluster of this machine's CPUs, on
#                             loopback (hydra.launcher.address= empty).
#
# It sets two arrays for the recipe's command line: `multirun` for a sweep over seeds (-m and,
# with RAY_SWEEP, the launcher) and `one_job` for what is a single run on this machine (nothing;
# with RAY_SWEEP, -m and the launcher: a sweep of one job, so that the launcher applies). A
# value that is not an address (RAY_SWEEP=nohost) is refused by the recipe's own check: one
# line, exit 2, nothing started.

case "${RAY_SWEEP:-}" in
    "") launcher=() ;;
    local) launcher=(hydra/launcher=ray_cluster "hydra.launcher.address=") ;;
    *) launcher=(hydra/launcher=ray_cluster "hydra.launcher.address=$RAY_SWEEP") ;;
esac
multirun=(-m "${launcher[@]}")
if [[ ${#launcher[@]} -eq 0 ]]; then
    one_job=()
else
    one_job=("${multirun[@]}")
fi
