# REINFORCE with a learned value baseline (TorchRL's ReinforceLoss) of the gain and the
# Jacobian mix on `hard`: the settings of common.yaml, and these.
defaults:
  - base_reinforce          # the typed schema (vbc_trl.runs.schema); the values are below and in common.yaml
  - common
  - _self_

env:
  scenario: hard
  batch_size: 16
  action: mix_gain      # the policy chooses x and lambda every cycle
  observation: full     # eq. 15 and what a gain scheduler needs

policy:
  hidden: [64, 64]      # tanh network for the mean; the std is learned
  std: 1.0              # the std at the start, in action units

critic:
  hidden: [64, 64]      # V(s), the baseline

collector:
  steps_per_batch: 64   # 2 workers x 16 robots x 64 steps = 2,048 frames per epoch
  total_frames: 1_000_000  # the run's length; epochs = total_frames // frames per epoch

loss:
  gamma: 0.99
  gae_lambda: 1.0       # 1: the discounted return minus V(s) (bootstrapped where a batch cuts)
  critic_coeff: 0.5

optim:
  name: adam
  lr: 1.0e-3
  anneal_lr: true       # linearly to 0 over the run
  max_grad_norm: 0.5    # empty for no clipping

checkpoint:
  every: 50

eval:
  scenario: ${env.scenario}

hydra:
  run:
    # made exclusively: a run started in the same second gets the name with -2 (vbc_trl.recipes)
    dir: ${vbc_unique_dir:${checkpoint.dir}/reinforce_${env.scenario}_${vbc_seed_tag:${seed},${seeds}}_${now:%Y%m%d-%H%M%S}}
  sweep:
    dir: ${vbc_unique_dir:${checkpoint.dir}/reinforce_${env.scenario}_sweep_${now:%Y%m%d-%H%M%S}}
    subdir: ${vbc_seed_tag:${seed},${seeds}}_${hydra.job.num}
