# The Push plateau (issue 22, part 1), pre-registered in PLAN.md beside this file: what each
# stage runs. examples/run_study.py reads it; nothing here may change once the first run started.
name: "The Push plateau: can any signal leave it? (PandaPushDense)"
code_commit: 42f2117c13b1e3f7323cf14341ca772d91063bc0 # the code every stage runs (a clean checkout of it: git worktree)
budget: 600               # cycles of ppo=fast (1,228,800 frames per run)
processes: 2              # each pack job as 2 processes of one physics thread (the same numbers)
common:
  - env=panda_push        # PandaPushDense
  - ppo=fast
  - form=effective
  - eval_every=50
  - eval_episodes=32
  - checkpoint_every=10
  - progress=false
variants:                 # the grids are part 1's; only part 1's selected value runs here
  original: {}
  original_entropy:
    grid_key: variant.entropy_coeff
    grid: [0.01, 0.03, 0.1]
  noise:
    overrides: [variant=noise, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  tvad:
    overrides: [variant=tvad, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  evad:
    overrides: [variant=evad, form.bonus_norm=running_std]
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
  rnd:                    # its transform normalises its own reward (bonus_norm refused); not packed
    grid_key: variant.c_int
    grid: [0.06, 0.3, 1.0]
    packed: false
stages:
  push:                   # every variant on the same 10 seeds, at part 1's selected coefficient
    seeds: {first: 300, count: 10}
    selection: ../decoy_study/selection.csv
