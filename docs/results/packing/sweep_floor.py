"""The thesis sweep's MuJoCo-alone floor on this machine, Reach and Push measured alike.

``python docs/results/packing/sweep_floor.py [rounds=3] [seeds=16] [threads=2]``

Issue 21 prices the full sweep (7 models x 20 seeds x 2 tasks x 500 ``angorapy`` cycles of
6,144 frames) against MuJoCo alone, and its 14.7 h floor priced Push's frames at Reach's.
This measures both tasks' floors the way ``examples/benchmark_train.py`` does
(:meth:`~torchrl_varcur.envs.PandaBatchEnv.physics_floor`: a pack of ``seeds`` x 12 copies,
one cycle's 512 control steps of ``mj_step`` on ``threads`` threads, no IK, no TorchRL), in
alternating rounds (the host drifts), and prints the sweep's hours at a physics share of
1.0, at the issue's goal share of 0.6, and the share that 24 h would need.
"""

from __future__ import annotations

import statistics
import sys

from torchrl_varcur.envs import PandaBatchEnv

TASKS = ("PandaReachDense", "PandaPushDense")  # conf/env/panda_reach.yaml, panda_push.yaml
NUM_ENVS, STEPS = 12, 512  # conf/ppo/angorapy.yaml: 12 workers x horizon 512 = 6,144 frames
FRAMES_PER_SEED = 500 * NUM_ENVS * STEPS  # a thesis-length seed: 500 cycles
SEEDS_PER_TASK = 7 * 20  # 7 models x 20 seeds


def floor(task: str, seeds: int, threads: int) -> float:
    """Frames/s of MuJoCo alone on a ``seeds``-seed pack of ``task``'s copies."""
    env = PandaBatchEnv(task, num_envs=NUM_ENVS, pack=list(range(seeds)), num_threads=threads)
    env.reset()
    try:
        return env.physics_floor(STEPS)
    finally:
        env.close()


def main(rounds: int = 3, seeds: int = 16, threads: int = 2) -> None:
    fps = {task: [] for task in TASKS}
    for r in range(rounds):
        for task in TASKS if r % 2 == 0 else TASKS[::-1]:
            fps[task].append(floor(task, seeds, threads))
            print(f"  round {r}: {task:<16s} {fps[task][-1]:8.0f} frames/s")
    median = {task: statistics.median(v) for task, v in fps.items()}
    hours = {task: SEEDS_PER_TASK * FRAMES_PER_SEED / median[task] / 3600 for task in TASKS}
    total = sum(hours.values())
    print(
        f"MuJoCo alone, {seeds * NUM_ENVS} copies on {threads} threads, medians of {rounds} rounds:"
    )
    for task in TASKS:
        print(
            f"  {task:<16s} {median[task]:8.0f} frames/s: {SEEDS_PER_TASK} x "
            f"{FRAMES_PER_SEED:,} frames / {median[task]:.0f} = {hours[task]:5.1f} h"
        )
    ratio = median[TASKS[0]] / median[TASKS[1]]
    print(f"  a Push frame costs {ratio:.2f} x a Reach frame of MuJoCo alone")
    print(f"  the sweep at a physics share of 1.0: {total:.1f} h")
    print(f"  at the issue's goal share of 0.6: {total / 0.6:.1f} h")
    print(f"  24 h needs a share of at least {total / 24:.2f} on both tasks")
    # A pack of K seeds steps K x the frames at the pack's rate: per seed, one seed's frames.
    per_seed = FRAMES_PER_SEED / median[TASKS[0]] / 60
    print(f"  a thesis-length Reach seed packed, at a share of 1.0: {per_seed:.2f} min")
    print(f"  5 min per seed needs a share of at least {per_seed / 5:.2f}, evaluations included")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
