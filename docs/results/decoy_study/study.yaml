# The decoy study (issue 18), pre-registered in PLAN.md beside this file: what each stage
# runs. examples/run_study.py reads it; nothing here may change once the first run started.
name: "Does valuing reward variance help PPO escape a deceptive optimum? (PandaReachDecoyDense)"
code_commit: 3318cdc461eb2fd6435d31118754c184b921f231  # the code every stage runs (a clean checkout of it: git worktree)
budget: 120               # cycles (B = 245,760 frames), docs/results/decoy_calibration/budget/
common:
  - env=panda_reach_decoy  # PandaReachDecoyDense at its frozen defaults (delta 0.05)
  - ppo=fast
  - form=effective
  - eval_every=10          # frames to solve: the first evaluation with success >= 0.5
  - eval_episodes=32
  - checkpoint_every=10
  - progress=false
variants:                  # the order stages run them in
  original: {}
  original_entropy:
    grid_key: variant.entropy_coeff   # c2
    grid: [0.01, 0.03, 0.1]
  noise:
    overrides: [variant=noise, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff  # c3
    grid: [0.06, 0.3, 1.0]
  absolute:
    overrides: [variant=absolute, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  tv:
    overrides: [variant=tv, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  tvad:
    overrides: [variant=tvad, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  ev:
    overrides: [variant=ev, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  evad:
    overrides: [variant=evad, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  evad_abs:
    overrides: [variant=evad_abs, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  tdv:
    overrides: [variant=tdv, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  tdvad:
    overrides: [variant=tdvad, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  rnd:                     # its transform already normalises (bonus_norm refused); not packed
    grid_key: variant.c_int
    grid: [0.06, 0.3, 1.0]
    packed: false
stages:
  screening:               # picks each variant's coefficient (PLAN.md, selection rule)
    seeds: {first: 100, count: 10}
    grid: all
  confirmation:            # the headline test: the selected coefficients, fresh seeds
    seeds: {first: 200, count: 20}
  sparse:                  # exploratory (delta_sparse 0.5 was never calibrated)
    seeds: {first: 400, count: 10}
    variants: [original, evad, tdv, rnd]
    overrides: [env=panda_reach_decoy_sparse]
