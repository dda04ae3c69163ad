# @package _global_
# Our preset for wall-clock on 2 CPU cores (differences from angorapy, and why):
# * 16 envs x 128 steps = 2,048 frames per cycle: batched physics is most efficient from
#   16 copies on, and shorter cycles give more policy updates per second of simulation;
# * minibatch 256 and 4 epochs: 32 larger updates per cycle instead of 288 small ones,
#   the optimiser's cost per frame drops ~4x;
# * 60 cycles (~123k frames): PandaReachDense is learned in that budget by `original`.
# Everything else (Beta policy, normalisation, clipping, lr) is as in angorapy, except where
# angorapy follows the thesis code and we keep our choice (advantage z-scoring per rollout,
# observation statistics merged once per rollout, policy head gain 0.01, mean action).
cycles: 60
num_envs: 16
ppo:
  name: fast
  frames_per_cycle: 2048
  epochs: 4
  minibatch_size: 256
  lr: 1.0e-3
  adam_eps: 1.0e-5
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
  num_cells: [64, 64]
  eval_action: mean
