variant:
  name: noise
  entropy_coeff: 0.0
  variance_coeff: 0.3
  signal: noise
  division: none
  c_int: 0.0
form:
  name: effective
  placement: advantage
  tv_trace_decay: none
  division_override: null
  ev_targets: remaining
  network_loss_scale: none
  network_loss: mse
  truncation_as_termination: false
  objective_sign: -1.0
  bonus_norm: running_std
env:
  name: PandaPushDense
  num_threads: 1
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
seed: 351
seeds: 5
processes: 2
cycles: 500
num_envs: 12
eval_every: 50
eval_episodes: 32
checkpoint_every: 10
resume: true
torch_threads: 1
progress: false
realised:
  variant: noise[variance_coeff=0.3]
  form: effective[bonus_norm=running_std]
  signal: noise
  division: none
  entropy_coeff: 0.0
  variance_coeff: 0.3
  placement: advantage
  tv_trace: false
  ev_targets: remaining
  network_loss_scale: none
  network_loss: mse
  truncation_as_termination: false
  objective_sign: -1.0
  bonus_norm: running_std
overrides:
- env=panda_push
- ppo=angorapy
- form=effective
- eval_every=50
- eval_episodes=32
- checkpoint_every=10
- progress=False
- cycles=500
- variant=noise
- form.bonus_norm=running_std
- variant.variance_coeff=0.3
- seed=350
- seeds=5
- processes=2
- env.num_threads=1
pack:
  seeds:
  - 350
  - 351
  - 352
  - 353
  - 354
  index: 1
