"""Per-episode outcomes of a rollout: success, and where the task has them, trapped (the
decoy), touched and how far the cube moved (Push) (spec section 11)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from torchrl_varcur.envs.tasks import PandaPush

_CUBE = PandaPush.observation_layout["cube_pos"]


def episode_outcomes(rollout: TensorDictBase, prefix: str = "") -> dict[str, float]:
    """Means over the episodes of ``rollout`` (``[N, T]``):

    * ``success``: the episode ended within the threshold of the goal;
    * ``trapped`` (with ``("next", "trapped")``): it ended within the threshold of the decoy;
    * ``touch_rate`` (with ``("next", "touching")``): the hand or a finger touched the cube
      at some step (the env counts contacts at every physics substep); ``cube_moved``: distance [m] between the cube at the episode's start and
      at its end (from the raw ``"observation"``; it includes the cube settling on the
      table at the start, about 0.07 mm).

    ``success`` and ``trapped`` count every episode that ends (``("next", "done")``) in the
    rollout, as the cycle reward does; ``touch_rate`` and ``cube_moved`` need the whole
    episode, so they count those that also start in it (``"step_count"`` 0, TorchRL's
    ``StepCounter``). Without such episodes the values are NaN. Keys are ``prefix + name``.
    """
    done = rollout.get(("next", "done"))[..., 0]
    step = rollout.get("step_count")[..., 0]
    # The step at which each step's episode began: a running max of episode-start indices.
    index = torch.arange(done.shape[-1], device=done.device).expand_as(done)
    begin = torch.where(step == 0, index, torch.full_like(index, -1)).cummax(-1).values
    complete = done & (begin >= 0)  # ends here, and began inside the rollout
    out = {}
    names = [("success", ("next", "success"))]
    if ("next", "trapped") in rollout.keys(True):
        names.append(("trapped", ("next", "trapped")))
    for name, key in names:
        out[prefix + name] = _mean(rollout.get(key)[..., 0][done].float())
    if ("next", "touching") in rollout.keys(True):
        touching = rollout.get(("next", "touching"))[..., 0].long()
        # Touches so far in the episode: cumulative counts reset at each start.
        total = touching.cumsum(-1)
        before = total.gather(-1, (begin - 1).clamp_min(0))
        before = torch.where(begin > 0, before, torch.zeros_like(before))
        touched = (total - before) > 0
        out[prefix + "touch_rate"] = _mean(touched[complete].float())
        start = rollout.get("observation")[..., _CUBE]
        start = start.gather(-2, begin.clamp_min(0)[..., None].expand_as(start))
        end = rollout.get(("next", "observation"))[..., _CUBE]
        moved = torch.linalg.vector_norm(end - start, dim=-1)
        out[prefix + "cube_moved"] = _mean(moved[complete])
    return out


def _mean(x: torch.Tensor) -> float:
    return x.mean().item() if x.numel() else math.nan


#: The rollout entry holding the signal the loss adds (sigma_hat, after ``bonus_norm``).
SIGNAL_KEY = "variance_bonus"


#: The signal before ``bonus_norm`` divided it (present only with ``bonus_norm``).
RAW_SIGNAL_KEY = "variance_bonus_raw"


def signal_magnitude(rollout: TensorDictBase) -> dict[str, float]:
    """With ``bonus_norm``: the rollout's mean ``|sigma_hat|`` before the normalisation
    (``variance_bonus_raw_abs_mean``) and after it (``variance_bonus_abs_mean``), over every
    step of the rollout; empty without ``bonus_norm`` (there the loss logs the signal's
    mean, ``variance_bonus_mean``)."""
    keys = rollout.keys(True)
    if RAW_SIGNAL_KEY not in keys or SIGNAL_KEY not in keys:
        return {}
    return {
        f"{RAW_SIGNAL_KEY}_abs_mean": _mean(rollout.get(RAW_SIGNAL_KEY).double().abs()),
        f"{SIGNAL_KEY}_abs_mean": _mean(rollout.get(SIGNAL_KEY).double().abs()),
    }


def signal_by_place(rollout: TensorDictBase) -> dict[str, float]:
    """Where the signal points, on the decoy tasks: the mean ``variance_bonus`` of the steps
    that end within the threshold of the decoy (``("next", "trapped")``, as
    ``variance_bonus_decoy``), of the goal (``("next", "success")``, ``variance_bonus_goal``)
    and everywhere else (``variance_bonus_elsewhere``); NaN where no step is there. Empty
    without a signal or a decoy."""
    keys = rollout.keys(True)
    if SIGNAL_KEY not in keys or ("next", "trapped") not in keys:
        return {}
    bonus = rollout.get(SIGNAL_KEY).reshape(rollout.shape)
    trapped = rollout.get(("next", "trapped"))[..., 0]
    success = rollout.get(("next", "success"))[..., 0] & ~trapped
    elsewhere = ~(trapped | success)
    return {
        f"{SIGNAL_KEY}_decoy": _mean(bonus[trapped].double()),
        f"{SIGNAL_KEY}_goal": _mean(bonus[success].double()),
        f"{SIGNAL_KEY}_elsewhere": _mean(bonus[elsewhere].double()),
    }
