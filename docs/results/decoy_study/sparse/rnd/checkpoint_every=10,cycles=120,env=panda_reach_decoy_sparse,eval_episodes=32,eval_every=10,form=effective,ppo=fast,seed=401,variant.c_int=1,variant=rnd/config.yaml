variant:
  name: rnd
  entropy_coeff: 0.0
  variance_coeff: 0.0
  signal: rnd
  division: none
  c_int: 1.0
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
  bonus_norm: none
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
seeds: 1
cycles: 120
num_envs: 16
eval_every: 10
eval_episodes: 32
checkpoint_every: 10
resume: false
torch_threads: 1
progress: false
realised:
  variant: rnd[c_int=1.0]
  form: effective
  signal: rnd
  division: none
  entropy_coeff: 0.0
  variance_coeff: 1.0
  placement: reward
  tv_trace: false
  ev_targets: remaining
  network_loss_scale: none
  network_loss: mse
  truncation_as_termination: false
  objective_sign: -1.0
  bonus_norm: none
overrides:
- env=panda_reach_decoy_sparse
- ppo=fast
- form=effective
- eval_every=10
- eval_episodes=32
- checkpoint_every=10
- progress=False
- cycles=120
- variant=rnd
- variant.c_int=1
- seed=401
- env.num_threads=1
