#!/usr/bin/env bash
# Confirmation's remaining sweeps (decoy study, issue 18), two at a time, each pack on one
# physics thread (env.num_threads is number-neutral): RUNLOG.md. The worktree of the plan's
# commit is /work/study, the runs directory /work/runs/decoy_study (the queue's paths).
queue="$(cd "$(dirname "$0")" && pwd)/confirmation_part2_queue.txt"
cd /work/study
export MUJOCO_GL=egl
run_one() {
  v=$(grep -o 'variant=[a-z_]*' <<<"$1" | head -1 | cut -d= -f2)
  echo "=== start $v $(date -u +%FT%TZ)"
  eval "$1" > /work/runs/confirmation_$v.log 2>&1
  echo "=== end $v rc=$? $(date -u +%FT%TZ)"
}
export -f run_one
tr '\n' '\0' < "$queue" | xargs -0 -P 2 -I{} bash -c 'run_one "$@"' _ {}
echo "=== queue done $(date -u +%FT%TZ)"
