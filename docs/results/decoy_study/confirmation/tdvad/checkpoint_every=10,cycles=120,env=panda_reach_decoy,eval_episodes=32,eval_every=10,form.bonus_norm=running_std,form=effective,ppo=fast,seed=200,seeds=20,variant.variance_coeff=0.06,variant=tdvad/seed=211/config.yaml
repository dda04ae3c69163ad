variant:
  name: tdvad
  entropy_coeff: 0.0
  variance_coeff: 0.06
  signal: tdv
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
  name: PandaReachDecoyDense
  num_threads: 1
  delta: 0.05
  delta_sparse: null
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
seed: 211
seeds: 20
cycles: 120
num_envs: 16
eval_every: 10
eval_episodes: 32
checkpoint_every: 10
resume: false
torch_threads: 1
progress: false
realised:
  variant: tdvad
  form: effective[bonus_norm=running_std]
  signal: tdv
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
- env=panda_reach_decoy
- ppo=fast
- form=effective
- eval_every=10
- eval_episodes=32
- checkpoint_every=10
- progress=False
- cycles=120
- variant=tdvad
- form.bonus_norm=running_std
- variant.variance_coeff=0.06
- seed=200
- seeds=20
- env.num_threads=1
pack:
  seeds:
  - 200
  - 201
  - 202
  - 203
  - 204
  - 205
  - 206
  - 207
  - 208
  - 209
  - 210
  - 211
  - 212
  - 213
  - 214
  - 215
  - 216
  - 217
  - 218
  - 219
  index: 11
