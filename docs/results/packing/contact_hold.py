"""What Push's contact hold costs, and whether MuJoCo's own rollout saves it.

``python docs/results/packing/contact_hold.py [copies=80] [rounds=15] [steps=20]``

Push's control step (:func:`~torchrl_varcur.envs.tasks.step_holding_contacts`) takes its 19
inner substeps one ``mj_step`` call at a time from Python, to hold the contact sensor's
largest value; Reach's takes them in one call. On the same Push copies, after the same
actions (IK included, outside the timing), this times per copy and control step: the hold
as it was before 2026-12-21 (``data.sensordata``, a new ndarray view each time, read at
every substep), the hold as it is (one view per step), the 19 substeps through
``mujoco.rollout`` (one C call returning every substep's sensordata), and the physics
without the hold (the floor), under random actions; interleaved rounds, medians. First, over 300 steps of the scripted pusher
(which touches the cube), the old hold and rollout's must leave every copy bitwise where the
hold does.
"""

from __future__ import annotations

import statistics
import sys
import time

import mujoco
import numpy as np
from mujoco import rollout

from torchrl_varcur.envs import PandaBatchEnv
from torchrl_varcur.envs.scripted import ScriptedPusher
from torchrl_varcur.envs.suite import N_SUB_STEPS
from torchrl_varcur.envs.tasks import step_holding_contacts

FIELDS = ("qpos", "qvel", "act", "qacc_warmstart", "sensordata", "ctrl", "mocap_pos", "time")


class RolloutHold:
    """The hold with its inner substeps in one ``mujoco.rollout`` call (the copy is its own
    scratch data: its state, warmstart, controls and mocap are passed as they are)."""

    def __init__(self, model):
        s = mujoco.mjtState
        self.full = int(s.mjSTATE_FULLPHYSICS)
        self.user = int(s.mjSTATE_CTRL) | int(s.mjSTATE_MOCAP_POS) | int(s.mjSTATE_MOCAP_QUAT)
        self.user |= int(s.mjSTATE_EQ_ACTIVE)
        n = N_SUB_STEPS - 1
        self.state = np.empty((1, mujoco.mj_stateSize(model, self.full)))
        self.control = np.empty((1, n, mujoco.mj_stateSize(model, self.user)))
        self.warm = np.empty((1, model.nv))
        self.sensors = np.empty((1, n, model.nsensordata))
        self.pool = rollout.Rollout(nthread=0)

    def __call__(self, model, data, address) -> None:
        mujoco.mj_step2(model, data)
        mujoco.mj_getState(model, data, self.state[0], self.full)
        mujoco.mj_getState(model, data, self.control[0, 0], self.user)
        self.control[0, 1:] = self.control[0, 0]
        self.warm[0] = data.qacc_warmstart
        self.pool.rollout_.rollout(
            [model], [data], N_SUB_STEPS - 1, self.user, self.state, self.warm,
            self.control, None, self.sensors, None,
        )  # fmt: skip
        most = self.sensors[0, :, address].max()
        mujoco.mj_step1(model, data)
        data.sensordata[address] = max(most, data.sensordata[address])


def hold_as_it_was(model, data, address) -> None:
    """The hold before 2026-12-21: the same calls and the same maximum, reading the contact
    sensor through ``data.sensordata`` (a new ndarray view each time) at every substep."""
    mujoco.mj_step2(model, data)
    most = 0.0
    for _ in range(N_SUB_STEPS - 1):
        mujoco.mj_step(model, data)
        most = max(most, data.sensordata[address])
    mujoco.mj_step1(model, data)
    data.sensordata[address] = max(most, data.sensordata[address])


def act(env, action) -> None:
    arm = env._chunk_arms[0]
    targets = env._controller.joint_targets(action, arm)
    for ctrl, q in zip(arm.ctrl, targets, strict=True):
        ctrl[:] = q


def main(copies: int = 80, rounds: int = 15, steps: int = 20) -> None:
    envs = [PandaBatchEnv("PandaPushDense", num_envs=copies, seed=0) for _ in range(3)]
    for env in envs:
        env.reset()
    model, address = envs[0]._model, envs[0]._contact_address
    hold = RolloutHold(model)
    pusher, touched = ScriptedPusher(copies), 0
    for _ in range(300):
        obs = envs[0]._observe()
        action = pusher(obs["observation"], obs["desired_goal"])
        for env in envs:
            act(env, action)
        for d in envs[0]._datas:
            step_holding_contacts(model, d, N_SUB_STEPS, address)
        for d in envs[1]._datas:
            hold(model, d, address)
        for d in envs[2]._datas:
            hold_as_it_was(model, d, address)
        touched += sum(d.sensordata[address] > 0 for d in envs[0]._datas)
        for other, name in ((envs[1], "rollout's hold"), (envs[2], "the hold as it was")):
            for a, b in zip(envs[0]._datas, other._datas, strict=True):
                for f in FIELDS:
                    if not np.array_equal(getattr(a, f), getattr(b, f)):
                        sys.exit(f"{name} differs in {f}: not the same step")
    print(
        f"{copies} Push copies, 300 scripted-pusher steps: the other two bitwise equal to "
        f"the hold ({touched} touching copy-steps)"
    )
    ways = {
        "the hold as it was": lambda d: hold_as_it_was(model, d, address),
        "the hold (step_holding_contacts)": lambda d: step_holding_contacts(
            model, d, N_SUB_STEPS, address
        ),
        "the hold through mujoco.rollout": lambda d: hold(model, d, address),
        "no hold (one mj_step call)": lambda d: step_holding_contacts(model, d, N_SUB_STEPS, None),
    }
    times = {name: [] for name in ways}
    rng = np.random.default_rng(2)
    for _ in range(rounds):
        for name, step in ways.items():
            elapsed = 0.0
            for _ in range(steps):
                act(envs[0], rng.uniform(-1, 1, (copies, 3)))
                start = time.perf_counter()
                for d in envs[0]._datas:
                    step(d)
                elapsed += time.perf_counter() - start
            times[name].append(elapsed / steps / copies * 1e6)
    floor = statistics.median(times["no hold (one mj_step call)"])
    print(f"us per copy and control step, medians of {rounds} interleaved rounds of {steps}:")
    for name, t in times.items():
        m, (q1, _, q3) = statistics.median(t), statistics.quantiles(t, n=4)
        print(f"  {name:34s} {m:7.1f}  ({m / floor:.3f} x no hold; rounds' IQR {q1:.1f}-{q3:.1f})")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
