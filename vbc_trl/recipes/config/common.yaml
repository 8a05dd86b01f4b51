# What every training recipe shares (recipes/dspg.py, reinforce.py, ppo.py), grouped by
# component; each recipe's file adds its policy, loss and optimiser and sets its own defaults
# over these. An empty value switches a component off. Every key is typed by the learner's
# schema (vbc_trl/runs/schema.py: a key it lacks or a value of another type is refused) and its
# bounds are checked at start-up (vbc_trl.runs.config.validate_config).
seed: 0
seeds: null             # REINFORCE, PPO: e.g. [0,1,2,3,4] trains these seeds side by side in one job,
                        # one run directory each (<job>/seed<k>/); null: the one seed of `seed`
resume: ""              # a checkpoint path to continue from; empty for a fresh run

env:
  scenario: random      # training starts (envs/<scenario>.yaml)
  features: analytic    # analytic (fast, default for training) or rendered
  batch_size: 8         # robots stepped together by one env instance (per worker)
  dynamics: on          # the scenario's limits, latency, noise, slip (docs/dynamics.md); off: none
  gain: 0.35            # phi, 1/s (when the policy does not choose the gain)
  max_steps: 300        # cycles before truncation (reward loss.failure_reward)
  action: mix           # what the policy chooses: mix (the paper), gain, mix_gain, or residual
  observation: paper    # paper (eq. 15) or full (eq. 15 and what a gain scheduler needs)
  gain_min: 0.05        # the gain an action maps to lies in (gain_min, gain_max), 1/s
  gain_max: 8.0
  mix: 1.0              # the Jacobian mix when the policy chooses the gain only
  base: ""              # residual: the classical controller MIX@GAIN it corrects (action 0 is it),
                        # e.g. the tuned a-jm@adaptive:5.228:2.749:42.09 of docs/results/ladder
  residual_scale: 4.0   # residual: the base gain times a factor in [1/this, this]

collector:
  backend: local        # local (Collector / MultiSyncCollector) or ray (docs/distributed.md)
  num_workers: 2        # local: 1: Collector in this process; >= 2: MultiSyncCollector. ray: actors
  ray_address: ""       # ray: host:port of a running cluster's head; empty: a local one on loopback
  cpus_per_worker: 1    # ray: CPUs reserved for each worker actor (never a GPU)
  max_restarts: 0       # replace a dead worker up to this many times (local: the whole collector); 0: stop the run (exit 1)
  steps_per_batch: 96   # env steps per worker per collector batch

loss:                   # the reward (eq. 17) and its discount
  gamma: 0.95
  reward_scale: 10.0    # R of eq. 17
  failure_reward: -10.0 # the reward of a failed step (a marker lost, or max_steps reached)
  w_fluctuation: 0.0    # weight of -||v_t - v_(t-1)||_1 in the reward (0: eq. 17 as printed)
  w_fluctuation_max:    # set: each episode draws its weight from [w_fluctuation, this]
                        # (seen by env.observation=preference); empty: every episode w_fluctuation
  step_cost: 0.0        # subtracted from every step's reward, so the return counts cycles (0: as printed)

checkpoint:
  dir: runs             # each run gets a directory under it (hydra.run.dir)
  every: 100            # epochs between checkpoints (and one at the end)
  keep_last: 5          # checkpoints kept: the last 5 and the best (BEST_BY); 0 keeps all
  signing_key: ""       # a key file (vbc-sign --new-key FILE): checkpoints are signed with it
                        # (HMAC-SHA256, docs/security.md); empty: the integrity record only
  require_signature: false  # resume= only a checkpoint signed with checkpoint.signing_key

logger:                 # TorchRL's loggers; none of them reaches the network unless told to
  backend: csv          # csv or tensorboard (<run>/logs), wandb (<run>/wandb), mlflow, or empty
                        # for none; tensorboard, wandb and mlflow each need the extra of their
                        # name: pip install "vbc-trl[tensorboard]" (or [wandb], [mlflow])
  project: vbc-trl      # wandb: the project; mlflow: the experiment (runs are named after <run>)
  wandb_mode: offline   # wandb: offline (files only; `wandb sync <run>/wandb/offline-run-*`
                        # uploads them) or online (needs `wandb login`)
  mlflow_uri: ""        # mlflow: a tracking URI (http://host:5000, sqlite:///...); empty: the
                        # SQLite store <run>/mlflow.db (`mlflow ui --backend-store-uri sqlite:///<run>/mlflow.db`)

resumed_from:           # set by resume=: the stored values of the keys a resumed run takes from
  checkpoint: {}        # its own command line or these defaults (where it writes, what it connects
  logger: {}            # to, what it trusts), kept for reference only; empty in a fresh run
  collector: {}

eval:
  every: 0              # epochs between evaluations on eval.scenario; 0 for none
  episodes: 10
  features: analytic
  scenario: paper

hydra:
  job:
    chdir: false
  output_subdir: .hydra
