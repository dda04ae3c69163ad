#!/usr/bin/env bash
# Peak memory of `seeds=16 processes=2` (ppo=angorapy, 2 cycles): the proportional set size
# (shared pages counted once) summed over the job, its forkserver and its parts, sampled
# every 0.5 s from /proc/<pid>/smaps_rollup. Run from the repository root, nothing else
# training: bash docs/results/packing/peak_memory_processes2.sh [run dir]
D=${1:-/tmp/memrun}
rm -rf "$D"
MUJOCO_GL=egl .venv/bin/python examples/train.py ppo=angorapy seeds=16 processes=2 cycles=2 \
  eval_every=2 checkpoint_every=2 progress=false logger=none hydra.run.dir="$D" > "$D.log" 2>&1 &
PID=$!
max=0; maxrss=0
while kill -0 $PID 2>/dev/null; do
  pids=$(pgrep -f "hydra.run.dir=$D"; pgrep -f "multiprocessing.forkserver import main"; pgrep -f "resource_tracker import main")
  tot=0; rss=0
  for p in $pids; do
    v=$(awk '/^Pss:/ {print $2}' /proc/$p/smaps_rollup 2>/dev/null); r=$(awk '/^Rss:/ {print $2}' /proc/$p/smaps_rollup 2>/dev/null)
    tot=$((tot + ${v:-0})); rss=$((rss + ${r:-0}))
  done
  [ $tot -gt $max ] && max=$tot; [ $rss -gt $maxrss ] && maxrss=$rss
  sleep 0.5
done
echo "peak PSS (sum over the job's processes): $((max/1024)) MiB; peak RSS sum: $((maxrss/1024)) MiB"
