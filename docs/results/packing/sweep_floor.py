"""The thesis sweep's MuJoCo-alone floor on this machine, Reach and Push measured alike.

``python docs/results/packing/sweep_floor.py [rounds=3] [reach_share=0.62] [seeds=16] [threads=2]``

Issue 21 prices the full sweep (7 models x 20 seeds x 2 tasks x 500 ``angorapy`` cycles of
6,144 frames) against MuJoCo alone, and its 14.7 h floor priced Push's frames at Reach's.
This measures both tasks' floors the way ``examples/benchmark_train.py`` does
(:meth:`~torchrl_varcur.envs.PandaBatchEnv.physics_floor`: a pack of ``seeds`` x 12 copies,
one cycle's 512 control steps of ``mj_step`` on ``threads`` threads, the arm holding its
controls; no IK, no TorchRL, and none of Push's per-substep contact reads), in alternating
rounds (the host drifts). It prints the sweep's hours at a physics share of 1.0, at the
issue's goal share of 0.6, and the share that 24 h would need.

Then an estimate from a measured Reach share (``reach_share``, the benchmark's share per
training cycle; evaluations and set-up left out): the work besides MuJoCo costs the same per
frame on both tasks, ``(1 / reach_share - 1) / floor_reach`` seconds, so Push's share is
higher, its physics being dearer. The thesis' Table 1 packs (docs/results/thesis_table1)
took 1.5 x as long on Push as on Reach: the model's ratio is printed beside it.
"""

from __future__ import annotations

import pathlib
import statistics
import sys

from hydra import compose, initialize_config_dir

from torchrl_varcur.envs import pack_physics_floor
from torchrl_varcur.trainers import register_configs

CONF = pathlib.Path(__file__).resolve().parents[3] / "conf"
SEEDS_PER_TASK = 7 * 20  # 7 models x 20 seeds


def thesis_config(env: str):
    """The training app's ``ppo=angorapy`` config on ``env`` (as ``train.py`` composes it)."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=["ppo=angorapy", f"env={env}"])


register_configs()
_CFGS = [thesis_config(env) for env in ("panda_reach", "panda_push")]
TASKS = tuple(cfg.env.name.value for cfg in _CFGS)  # PandaReachDense, PandaPushDense
NUM_ENVS, CYCLES = _CFGS[0].num_envs, _CFGS[0].cycles  # 12 workers, 500 cycles
STEPS = _CFGS[0].ppo.frames_per_cycle // NUM_ENVS  # horizon 512
FRAMES_PER_SEED = CYCLES * NUM_ENVS * STEPS  # a thesis-length seed: 3,072,000 frames


def floor(task: str, seeds: int, threads: int) -> float:
    """Frames/s of MuJoCo alone on a ``seeds``-seed pack of ``task``'s copies."""
    return pack_physics_floor(
        task, num_envs=NUM_ENVS, seeds=seeds, num_threads=threads, steps=STEPS
    )


def main(rounds: int = 3, reach_share: float = 0.62, seeds: int = 16, threads: int = 2) -> None:
    if not 0 < reach_share <= 1:
        raise ValueError(f"reach_share must be in (0, 1], got {reach_share!r}")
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
    beyond = " (above 1: out of reach)" if per_seed > 5 else ""
    print(
        f"  5 min per seed needs a share of at least {per_seed / 5:.2f}, evaluations included{beyond}"
    )
    push_seed = FRAMES_PER_SEED / median[TASKS[1]] / 60
    print(f"  a thesis-length Push seed packed, at a share of 1.0: {push_seed:.2f} min")
    # Seconds per frame: MuJoCo's on each task, and the rest's, the same on both.
    physics = {task: 1 / median[task] for task in TASKS}
    rest = (1 / reach_share - 1) * physics[TASKS[0]]
    cost = {task: physics[task] + rest for task in TASKS}
    push_share = physics[TASKS[1]] / cost[TASKS[1]]
    estimate = sum(SEEDS_PER_TASK * FRAMES_PER_SEED * c for c in cost.values()) / 3600
    print(f"at a Reach share of {reach_share:.2f} per training cycle (evaluations left out):")
    print(
        f"  Push's share {push_share:.2f}; Push / Reach time {cost[TASKS[1]] / cost[TASKS[0]]:.2f}"
    )
    print(f"  the sweep: {estimate:.1f} h ({estimate / 24:.2f} x the 24 h target)")
    # The Reach share s that gives 24 h at these floors: 140 x frames x ((2 / s - 1) / floor_reach
    # + 1 / floor_push) = 24 h.
    spare = 24 * 3600 / (SEEDS_PER_TASK * FRAMES_PER_SEED) - physics[TASKS[1]]
    if spare <= 0:
        print("  24 h at these floors: out of reach at any share (MuJoCo alone on Push exceeds it)")
    else:
        needed = 2 / (1 + median[TASKS[0]] * spare)
        beyond = " (above 1: out of reach)" if needed > 1 else ""
        print(
            f"  24 h at these floors needs a Reach share of {needed:.2f} per training cycle{beyond}"
        )


if __name__ == "__main__":
    args = sys.argv[1:]
    main(*(float(a) if i == 1 else int(a) for i, a in enumerate(args)))
