#!/usr/bin/env bash
# Confirmation's remaining sweeps (decoy study, issue 18), two at a time, each pack on one
# physics thread (env.num_threads is number-neutral): RUNLOG.md. The worktree of the plan's
# commit is /work/study, the runs directory /work/runs/decoy_study (the queue's paths).
# Usage: confirmation_part2.sh [QUEUE] (default: confirmation_part2_queue.txt beside it; the
# sparse stage ran `confirmation_part2.sh sparse_queue.txt`, its logs named sparse_<variant>).
here="$(cd "$(dirname "$0")" && pwd)"
queue="$here/${1:-confirmation_part2_queue.txt}"
stage=$(basename "$queue" | cut -d_ -f1)
cd /work/study
export MUJOCO_GL=egl
run_one() {
  v=$(grep -o 'variant=[a-z_]*' <<<"$1" | head -1 | cut -d= -f2)
  echo "=== start $v $(date -u +%FT%TZ)"
  eval "$1" > /work/runs/${stage}_$v.log 2>&1
  echo "=== end $v rc=$? $(date -u +%FT%TZ)"
}
export -f run_one
export stage
tr '\n' '\0' < "$queue" | xargs -0 -P 2 -I{} bash -c 'run_one "$@"' _ {}
echo "=== queue done $(date -u +%FT%TZ)"
