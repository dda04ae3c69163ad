"""Steps per second of the Panda suite against the physical limit, in one process.

The limit is a plain ``mujoco.mj_step`` loop (20 substeps per control step) on the env's own
compiled model with the arm holding its pose. Everything runs on one core (one torch thread,
no env threads). Usage: ``python examples/benchmark_env.py [--seconds 3]``.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
import torch
from torchrl.envs import DMControlWrapper

from torchrl_varcur.envs import load, make_env
from torchrl_varcur.envs.panda_model import NEUTRAL_QPOS
from torchrl_varcur.envs.suite import N_SUB_STEPS


def timed(fn, seconds: float) -> float:
    """Calls ``fn`` (which returns the number of env steps it made) until ``seconds`` pass."""
    fn()  # warm-up
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        steps += fn()
    return steps / (time.perf_counter() - start)


def mj_step_limit(name: str):
    physics = load(name, random=0).physics
    model, data = physics.model.ptr, mujoco.MjData(physics.model.ptr)
    data.qpos[:7] = data.ctrl[:7] = NEUTRAL_QPOS

    def run():
        for _ in range(50):
            mujoco.mj_step(model, data, N_SUB_STEPS)
        return 50

    return run


def torchrl_rollout(env, num_envs: int):
    def run():
        env.rollout(50, break_when_any_done=False)
        return 50 * num_envs

    return run


def panda_gym(name: str):
    import gymnasium as gym
    import panda_gym  # noqa: F401  (registers the envs)

    env = gym.make(name)
    env.reset(seed=0)

    def run():
        for _ in range(50):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()
        return 50

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for task, gym_name in (
        ("PandaReachDense", "PandaReachDense-v3"),
        ("PandaPushDense", "PandaPushDense-v3"),
    ):
        limit = timed(mj_step_limit(task), args.seconds)
        rows = [("mj_step loop (limit)", limit)]
        for n in (1, 16, 64):
            rows.append(
                (
                    f"batched env x{n}",
                    timed(torchrl_rollout(make_env(task, n, seed=0), n), args.seconds),
                )
            )
        wrapped = DMControlWrapper(load(task, random=0))
        rows.append(
            ("dm_control env + DMControlWrapper", timed(torchrl_rollout(wrapped, 1), args.seconds))
        )
        try:
            rows.append(
                (f"panda-gym {gym_name} (PyBullet)", timed(panda_gym(gym_name), args.seconds))
            )
        except ImportError:
            rows.append(
                (f"panda-gym {gym_name}: not installed (pip install panda-gym)", float("nan"))
            )
        print(f"\n{task}: control steps per second on one core")
        for label, sps in rows:
            print(f"  {label:<48s} {sps:9.0f} steps/s  {sps / limit:6.2f} x limit")
        pg = rows[-1][1]
        if np.isfinite(pg):
            x16, x64 = rows[2][1] / pg, rows[3][1] / pg
            print(f"  batched x16 / panda-gym: {x16:.1f} x; x64 / panda-gym: {x64:.1f} x")


if __name__ == "__main__":
    main()
