# DSPG training (paper sections 3.2-3.3, 4.2). Grouped by component; an empty value switches
# a component off. Every key is checked at start-up (vbc_trl.config.validate_config).
seed: 0
resume: ""              # a checkpoint path to continue from; empty for a fresh run

env:
  scenario: random      # training starts (envs/random.yaml); evaluation uses envs/paper.yaml
  features: analytic    # analytic (fast, default for training) or rendered
  batch_size: 8         # robots stepped together by one env instance (per worker)
  dynamics: on          # limits, latency, noise, slip (docs/dynamics.md); off for the ideal loop
  gain: 0.35            # phi, 1/s (when the policy does not choose the gain)
  max_steps: 300        # cycles before truncation (reward -10)
  action: mix           # what the policy chooses: mix (the paper), gain, or mix_gain
  observation: paper    # paper (eq. 15) or full (eq. 15 and what a gain scheduler needs)
  gain_min: 0.05        # the gain an action maps to lies in (gain_min, gain_max), 1/s
  gain_max: 8.0
  mix: 1.0              # the Jacobian mix when the policy chooses the gain only

policy:
  hidden: [20, 40]      # the paper's 4 -> 20 -> 40 -> 1 sigmoid network
  std: 0.5              # exploration std of eq. 14 at epoch 0, in action units
  std_final: 0.5        # linearly annealed to this over optim.epochs (equal: no annealing)

collector:
  backend: local        # local (Collector / MultiSyncCollector) or ray (docs/distributed.md)
  num_workers: 2        # local: 1: Collector in this process; >= 2: MultiSyncCollector. ray: actors
  ray_address: ""       # ray: host:port of a running cluster's head; empty: a local one on loopback
  cpus_per_worker: 1    # ray: CPUs reserved for each worker actor (never a GPU)
  max_restarts: 0       # ray: replace a dead worker up to this many times; 0: stop the run (exit 1)
  episodes_per_epoch: 16  # N of eq. 11: complete episodes per update
  steps_per_batch: 96   # env steps per worker per batch; episodes left over after an update,
                        # or running across one, feed the next update (docs/results.md)

loss:
  gamma: 0.95
  normalize_returns: false  # standardise G over the batch (off: as in the paper)
  baseline: ""          # "" (none, as in the paper) or "mean"
  reward_scale: 10.0    # R of eq. 17
  failure_reward: -10.0
  w_fluctuation: 0.0    # weight of -||v_t - v_(t-1)||_1 in the reward (0: eq. 17 as printed)

optim:
  name: sgd             # sgd: plain gradient ascent of eq. 12; adam as an option
  epochs: 1_000         # T_max of eq. 13; one epoch = one update on episodes_per_epoch episodes
  lr_max: 0.5           # eta_max
  lr_min: 0.001         # eta_min
  max_grad_norm: 1.0    # clip the gradient norm; empty for no clipping

checkpoint:
  dir: runs             # each run gets runs/<scenario>_seed<seed>_<time>/
  every: 100            # epochs between checkpoints (and one at the end)

logger:
  backend: csv          # csv, tensorboard, or empty for none

eval:
  every: 0              # epochs between evaluations on the paper scenario; 0 for none
  episodes: 10
  features: analytic

hydra:
  run:
    dir: ${checkpoint.dir}/${env.scenario}_seed${seed}_${now:%Y%m%d-%H%M%S}
  job:
    chdir: false
  output_subdir: .hydra
