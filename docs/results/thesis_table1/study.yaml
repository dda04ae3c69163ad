# The thesis' Table 1, as run (issue 22, part 2), pre-registered in PLAN.md beside this file:
# what each stage runs. examples/run_study.py reads it; nothing here may change once the
# first run started.
name: "The thesis' Table 1 as run: seed noise and pseudo-replication (PandaReachDense, PandaPushDense)"
code_commit: 42f2117c13b1e3f7323cf14341ca772d91063bc0 # the code every stage runs (a clean checkout of it: git worktree)
budget: 60                # cycles of ppo=angorapy (368,640 frames per run)
processes: 2              # each pack job as 2 processes of one physics thread (the same numbers)
common:
  - ppo=angorapy          # the thesis' PPO (spec section 7)
  - form=thesis_as_run    # the thesis code's form: the variance term never reaches the gradient
  - eval_every=30
  - eval_episodes=32
  - checkpoint_every=10
  - progress=false
variants:                 # the thesis' 7 models at its coefficients (c3 0.06, kappa 0.99); order fixes the seeds
  original: {}
  absolute: {}
  noise: {}
  tv: {}
  tvad: {}
  ev: {}
  evad: {}
stages:
  reach:                  # model i on seeds 1000 + 10 i ... 1000 + 10 i + 9: disjoint, as the thesis' unseeded runs
    seeds: {first: 1000, count: 10, stride: 10}
    grid: all
    overrides: [env=panda_reach]
  push:
    seeds: {first: 1000, count: 10, stride: 10}
    grid: all
    overrides: [env=panda_push]
  control_reach:          # the control: every model on the same 3 seeds
    seeds: {first: 2000, count: 3}
    grid: all
    overrides: [env=panda_reach]
  control_push:
    seeds: {first: 2000, count: 3}
    grid: all
    overrides: [env=panda_push]
