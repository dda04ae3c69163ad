"""Scripted controllers for the Panda tasks: references for tests and demos, not learners."""

from __future__ import annotations

import numpy as np

from torchrl_varcur.envs.tasks import ACTION_SCALE, PandaPush, PandaReach, PandaReachDecoy

_REACH, _PUSH = PandaReach.observation_layout, PandaPush.observation_layout
_DECOY = PandaReachDecoy.observation_layout
TARGETS = ("goal", "decoy")


def reach_action(tcp: np.ndarray, goal: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """Proportional controller: displacement toward the goal, ``clip(k (g - p) / 0.05, -1, 1)``."""
    return np.clip(gain * (goal - tcp) / ACTION_SCALE, -1.0, 1.0)


class ScriptedPusher:
    """Three phases per copy: above the point behind the cube, down to the table, push.

    Works on ``[N, ...]`` arrays of the Push observation; falls back to the first phase
    whenever the hand leaves the cube-goal line by more than 2 cm.
    """

    def __init__(self, num_envs: int = 1):
        self.phase = np.zeros(num_envs, dtype=np.int64)

    def __call__(self, observation: np.ndarray, goal: np.ndarray) -> np.ndarray:
        tcp, cube = observation[:, _PUSH["tcp_pos"]], observation[:, _PUSH["cube_pos"]]
        to_goal = goal[:, :2] - cube[:, :2]
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        u = to_goal / np.maximum(dist, 1e-9)
        behind = cube[:, :2] - 0.05 * u
        rel = tcp[:, :2] - cube[:, :2]
        lateral = np.linalg.norm(rel - (rel * u).sum(1, keepdims=True) * u, axis=1)
        self.phase[(self.phase == 2) & (lateral > 0.02)] = 0
        above = np.concatenate([behind, np.full_like(dist, 0.10)], axis=1)
        low = np.concatenate([behind, np.full_like(dist, 0.02)], axis=1)
        self.phase[(self.phase == 0) & (np.linalg.norm(above - tcp, axis=1) < 0.01)] = 1
        self.phase[(self.phase == 1) & (np.linalg.norm(low - tcp, axis=1) < 0.01)] = 2
        push = np.concatenate(
            [tcp[:, :2] + 0.5 * u * np.minimum(dist, 0.05), np.full_like(dist, 0.02)], axis=1
        )
        target = np.select([self.phase[:, None] == 0, self.phase[:, None] == 1], [above, low], push)
        return reach_action(tcp, target)


def scripted_policy(name: str, num_envs: int, target: str = "goal"):
    """A TensorDict policy (``td -> td`` with ``"action"``) running the task's scripted controller.

    On the decoy tasks, ``target="decoy"`` heads for the decoy instead of the goal: the
    policy a trapped learner ends up as (the calibration's reference for "trapped").
    """
    import torch

    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
    if target == "decoy" and "Decoy" not in name:
        raise ValueError(f"{name} has no decoy to head for")
    pusher = ScriptedPusher(num_envs) if "Push" in name else None

    def policy(td):
        obs, goal = td["observation"].cpu().numpy(), td["desired_goal"].cpu().numpy()
        if target == "decoy":
            goal = obs[:, _DECOY["decoy_pos"]]
        action = (
            reach_action(obs[:, _REACH["tcp_pos"]], goal) if pusher is None else pusher(obs, goal)
        )
        return td.set("action", torch.as_tensor(action, dtype=torch.float32, device=td.device))

    return policy


def scripted_outcomes(
    name: str, episodes: int = 200, seed: int = 0, target: str = "goal", **task_kwargs
) -> dict[str, float]:
    """``episodes`` episodes of the scripted policy to ``target``: mean return, and the
    fractions ending in success and (on the decoy tasks) trapped. The calibration's
    reference (spec section 11): the goal policy must succeed and out-earn the decoy's."""
    from torchrl_varcur.envs.batched import make_env
    from torchrl_varcur.envs.tasks import EPISODE_STEPS

    env = make_env(name, num_envs=episodes, seed=seed, **task_kwargs)
    td = env.rollout(
        EPISODE_STEPS, policy=scripted_policy(name, episodes, target), break_when_any_done=False
    )
    out = {
        "return": td["next", "reward"].sum(-2).mean().item(),
        "success": td["next", "success"][:, -1].float().mean().item(),
    }
    if ("next", "trapped") in td.keys(True):
        out["trapped"] = td["next", "trapped"][:, -1].float().mean().item()
    return out
