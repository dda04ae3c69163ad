# @package _global_
# The thesis' PPO: AngoraPy defaults as listed in spec section 7, and what the thesis code
# did where the spec leaves it open (the keys marked "AngoraPy"; `fast` keeps ours).
cycles: 500                # collect-and-optimise cycles
num_envs: 12               # workers
ppo:
  name: angorapy
  frames_per_cycle: 6144   # 12 workers x horizon 512
  epochs: 3
  minibatch_size: 64
  lr: 1.0e-3               # Adam, constant
  adam_eps: 1.0e-5
  gamma: 0.99
  lmbda: 0.95
  kappa: 0.99              # variance discount of the estimators (trace decay kappa * lmbda)
  clip_epsilon: 0.2
  critic_coeff: 0.5        # c1; the value loss is 0.5 * squared error
  clip_value: 0.2          # value clipping around the rollout values
  max_grad_norm: null      # no gradient clipping
  normalize_advantage: true  # z-scored ...
  advantage_norm_scope: worker  # ... per worker's 512 steps (AngoraPy) | rollout
  reset_per_cycle: true    # every cycle starts from a reset env
  obs_norm: true           # running observation normalisation, clipped to +-10 ...
  obs_norm_every_step: true  # ... merged at every step (AngoraPy) | false: once per rollout
  obs_norm_raw_reset: true   # ... an episode's first input left unnormalised (AngoraPy)
  reward_scaling: true     # reward / running std of the discounted return, clipped to +-10
  policy: beta             # beta (alpha, beta = 1 + softplus) | tanh_normal
  policy_out_gain: 1.0     # orthogonal gain of the Beta head (AngoraPy: 1; ours: 0.01)
  num_cells: [64, 64]      # separate tanh MLPs for policy, value and variance network
  eval_action: mode        # evaluation acts with the policy's mode (AngoraPy) | mean
