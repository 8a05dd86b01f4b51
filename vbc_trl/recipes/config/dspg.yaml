# DSPG training (paper sections 3.2-3.3, 4.2): the settings of common.yaml, and these.
defaults:
  - base_dspg          # the typed schema (vbc_trl.runs.schema); the values are below and in common.yaml
  - common
  - _self_

env:
  batch_size: 16        # robots per env (per worker): TorchRL's cost per env step shared by 16

policy:
  hidden: [20, 40]      # the paper's 4 -> 20 -> 40 -> 1 sigmoid network
  std: 0.5              # exploration std of eq. 14 at epoch 0, in action units
  std_final: 0.5        # linearly annealed to this over optim.epochs (equal: no annealing)

collector:
  steps_per_batch: 48   # 2 workers x 16 robots x 48 steps = 1,536 frames per collector batch
  episodes_per_epoch: 16  # N of eq. 11: complete episodes per update; episodes left over
                          # after an update, or running across one, feed the next update

loss:
  normalize_returns: false  # standardise G over the batch (off: as in the paper)
  baseline: ""          # "" (none, as in the paper) or "mean"

optim:
  name: sgd             # sgd: plain gradient ascent of eq. 12; adam as an option
  epochs: 1_000         # T_max of eq. 13; one epoch = one update on episodes_per_epoch episodes
  lr_max: 0.5           # eta_max
  lr_min: 0.001         # eta_min
  max_grad_norm: 1.0    # clip the gradient norm; empty for no clipping

hydra:
  run:
    # made exclusively: a run started in the same second gets the name with -2 (vbc_trl.recipes)
    dir: ${vbc_unique_dir:${checkpoint.dir}/${env.scenario}_seed${seed}_${now:%Y%m%d-%H%M%S}}
  sweep:
    dir: ${vbc_unique_dir:${checkpoint.dir}/dspg_${env.scenario}_sweep_${now:%Y%m%d-%H%M%S}}
    subdir: seed${seed}_${hydra.job.num}
