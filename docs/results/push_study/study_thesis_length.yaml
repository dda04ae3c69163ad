# The Push plateau at thesis length (issue 22, part 1's extension), pre-registered by the rule
# in PLAN.md beside this file, written after the decoy study's confirmation was committed
# (155fe50) and before any run of it. examples/run_study.py reads it; nothing here may change
# once the first run started.
#
# "Best two": of the Push study's seven variants other than original, the two with the most
# solved runs in the decoy study's confirmation (../decoy_study/headline.csv; ties: the smaller
# Holm-adjusted Fisher p, then the plan's order): rnd (13/20 solved), then noise (4/20; tdv and
# tdvad solved 3/20, original_entropy, tvad and evad 2/20). Each at the decoy study's selected
# coefficient (../decoy_study/selection.csv): rnd c_int = 1, noise c3 = 0.3.
#
# The code is the Push study's (code_commit below); a clean checkout of it does not hold this
# file, so the stage runs from a worktree of 9946342 (42f2117's code) given this file's path:
#   .venv/bin/python examples/run_study.py plan=<main>/docs/results/push_study/study_thesis_length.yaml \
#       stage=thesis_length runs=<runs> selection=<main>/docs/results/decoy_study/selection.csv
name: "The Push plateau at thesis length: original and part 1's best two (PandaPushDense, ppo=angorapy)"
code_commit: 42f2117c13b1e3f7323cf14341ca772d91063bc0 # the Push study's code
budget: 500               # cycles of ppo=angorapy (3,072,000 frames per run), the thesis' length
processes: 2              # each pack job of 5 seeds as 2 processes of one physics thread (the same numbers), as the Push study
common:
  - env=panda_push        # PandaPushDense
  - ppo=angorapy          # the thesis' PPO (spec section 7)
  - form=effective
  - eval_every=50
  - eval_episodes=32
  - checkpoint_every=10
  - progress=false
variants:
  original: {}
  noise:
    overrides: [variant=noise, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff  # c3
    grid: [0.06, 0.3, 1.0]
  rnd:                    # its transform normalises its own reward (bonus_norm refused); not packed
    grid_key: variant.c_int
    grid: [0.06, 0.3, 1.0]
    packed: false
stages:
  thesis_length:          # seeds 350-354 for each, at part 1's selected coefficient
    seeds: {first: 350, count: 5}
    selection: ../decoy_study/selection.csv
