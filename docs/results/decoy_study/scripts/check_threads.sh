#!/usr/bin/env bash
# The confirmation's part 2 ran its packs on one physics thread, part 1 on two (RUNLOG.md):
# the study's code, one thread, seeds 200-201 for 10 cycles (a packed seed does not depend on
# the pack's other seeds), against part 1's committed records of original (two threads).
# Run from the repository root of the main checkout; the study's worktree is /work/study.
set -euo pipefail
main=$(pwd)
rm -rf /tmp/threadcheck
(cd /work/study && MUJOCO_GL=egl .venv/bin/python examples/train.py env=panda_reach_decoy \
  ppo=fast form=effective eval_every=10 eval_episodes=32 checkpoint_every=10 progress=false \
  cycles=10 variant=original seed=200 seeds=2 env.num_threads=1 hydra.run.dir=/tmp/threadcheck \
  > /tmp/threadcheck.log 2>&1)
"$main/.venv/bin/python" - <<'PY'
import glob

import pandas as pd

TIMES = ("wall_time", "fps", "time_collect", "time_estimate", "time_update")
ref_dir = glob.glob("docs/results/decoy_study/confirmation/original/*/")[0]
for seed in (200, 201):
    a = pd.read_csv(f"/tmp/threadcheck/seed={seed}/metrics.csv")
    b = pd.read_csv(f"{ref_dir}seed={seed}/metrics.csv").iloc[: len(a)]
    cols = [c for c in a.columns if c in b.columns and c not in TIMES]
    same = [c for c in cols if ((a[c] == b[c]) | (a[c].isna() & b[c].isna())).all()]
    print(f"seed {seed}: {len(a)} cycles, {len(same)} of {len(cols)} columns equal bitwise"
          f" (all but the timings): {'yes' if len(same) == len(cols) else 'NO'}")
PY
