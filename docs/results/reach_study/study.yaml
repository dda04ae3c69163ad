# PandaReachDense with 10 seeds at part 1's coefficients (issue 22, part 3), pre-registered
# in PLAN.md beside this file. examples/run_study.py reads it; nothing here may change once
# the first run started.
name: "No local optimum: does any signal hurt on PandaReachDense? (10 seeds, part 1's coefficients)"
code_commit: 42f2117c13b1e3f7323cf14341ca772d91063bc0 # the code every stage runs (a clean checkout of it: git worktree)
budget: 60                # cycles of ppo=fast (122,880 frames), as the committed Reach study
processes: 2              # each pack job as 2 processes of one physics thread (the same numbers)
common:
  - env=panda_reach       # PandaReachDense
  - ppo=fast
  - form=effective
  - eval_every=10
  - eval_episodes=32
  - checkpoint_every=10
  - progress=false
variants:                 # part 1's, with their grids; only part 1's selected value runs here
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
  tvad_abs:                # not in part 1: the thesis' c3 (0.06), normalised as the others
    overrides: [variant=tvad_abs, form.bonus_norm=running_std]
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
  reach:                  # every variant on seeds 0-9, at part 1's selected coefficient
    seeds: {first: 0, count: 10}
    selection: ../decoy_study/selection.csv
