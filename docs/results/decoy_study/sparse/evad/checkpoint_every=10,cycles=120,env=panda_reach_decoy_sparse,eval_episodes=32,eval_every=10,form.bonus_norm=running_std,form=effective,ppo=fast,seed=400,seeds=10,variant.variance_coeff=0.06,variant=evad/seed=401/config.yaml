variant:
  name: evad
  entropy_coeff: 0.0
  variance_coeff: 0.06
  signal: ev
  division: signed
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
  name: PandaReachDecoy
  num_threads: 1
  delta: null
  delta_sparse: 0.5
  decoy_distance:
  - 0.08
  - 0.12
  goal_distance:
  - 0.22
  - 0.28
  min_angle: 135.0
ppo:
  name: fast
  frames_per_cycle: 2048
  epochs: 4
  minibatch_size: 256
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
  advantage_norm_scope: rollout
  reset_per_cycle: true
  obs_norm: true
  obs_norm_every_step: false
  obs_norm_raw_reset: false
  reward_scaling: true
  policy: beta
  policy_out_gain: 0.01
  num_cells:
  - 64
  - 64
  eval_action: mean
logger:
  backend: csv
  project: torchrl_varcur
  offline: true
seed: 401
seeds: 10
cycles: 120
num_envs: 16
eval_every: 10
eval_episodes: 32
checkpoint_every: 10
resume: false
torch_threads: 1
progress: false
realised:
  variant: evad
  form: effective[bonus_norm=running_std]
  signal: ev
  division: signed
  entropy_coeff: 0.0
  variance_coeff: 0.06
  placement: advantage
  tv_trace: false
  ev_targets: remaining
  network_loss_scale: none
  network_loss: mse
  truncation_as_termination: false
  objective_sign: -1.0
  bonus_norm: running_std
overrides:
- env=panda_reach_decoy_sparse
- ppo=fast
- form=effective
- eval_every=10
- eval_episodes=32
- checkpoint_every=10
- progress=False
- cycles=120
- variant=evad
- form.bonus_norm=running_std
- variant.variance_coeff=0.06
- seed=400
- seeds=10
- env.num_threads=1
pack:
  seeds:
  - 400
  - 401
  - 402
  - 403
  - 404
  - 405
  - 406
  - 407
  - 408
  - 409
  index: 1
