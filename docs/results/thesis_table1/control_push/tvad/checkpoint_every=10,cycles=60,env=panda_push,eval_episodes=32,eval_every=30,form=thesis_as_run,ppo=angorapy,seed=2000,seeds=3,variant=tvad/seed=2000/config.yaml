variant:
  name: tvad
  entropy_coeff: 0.0
  variance_coeff: 0.06
  signal: tv
  division: signed
  c_int: 0.0
form:
  name: thesis_as_run
  placement: objective
  tv_trace_decay: kappa_lmbda
  division_override: signed_batch_mean
  ev_targets: as_run
  network_loss_scale: c3
  network_loss: clipped_half_mse
  truncation_as_termination: true
  objective_sign: 1.0
  bonus_norm: none
env:
  name: PandaPushDense
  num_threads: 2
  delta: null
  delta_sparse: null
  decoy_distance: null
  goal_distance: null
  min_angle: null
ppo:
  name: angorapy
  frames_per_cycle: 6144
  epochs: 3
  minibatch_size: 64
  lr: 0.001
  adam_eps: 1.0e-05
  gamma: 0.99
  lmbda: 0.95
  kappa: 0.99
  clip_epsilon: 0.2
  critic_coeff: 0.5
  clip_value: 0.2
  max_grad_norm: null
  normalize_advantage: true
  advantage_norm_scope: worker
  reset_per_cycle: true
  obs_norm: true
  obs_norm_every_step: true
  obs_norm_raw_reset: true
  reward_scaling: true
  policy: beta
  policy_out_gain: 1.0
  num_cells:
  - 64
  - 64
  eval_action: mode
logger:
  backend: csv
  project: torchrl_varcur
  offline: true
seed: 2000
seeds: 3
processes: 1
cycles: 60
num_envs: 12
eval_every: 30
eval_episodes: 32
checkpoint_every: 10
resume: false
torch_threads: 1
progress: false
realised:
  variant: tvad
  form: thesis_as_run
  signal: tv
  division: signed_batch_mean
  entropy_coeff: 0.0
  variance_coeff: 0.06
  placement: objective
  tv_trace: true
  ev_targets: as_run
  network_loss_scale: c3
  network_loss: clipped_half_mse
  truncation_as_termination: true
  objective_sign: 1.0
  bonus_norm: none
overrides:
- ppo=angorapy
- form=thesis_as_run
- eval_every=30
- eval_episodes=32
- checkpoint_every=10
- progress=False
- cycles=60
- env=panda_push
- variant=tvad
- seed=2000
- seeds=3
- env.num_threads=2
pack:
  seeds:
  - 2000
  - 2001
  - 2002
  index: 0
