"""Per-episode outcomes of a rollout against a naive loop over its episodes."""

import math

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_varcur.trainers.outcomes import episode_outcomes


def rollout(seed=0, N=4, T=23, L=7):
    """Episodes of length L, the first one of some rows begun before the rollout."""
    g = torch.Generator().manual_seed(seed)
    offset = torch.randint(0, L, (N, 1), generator=g)
    step = (torch.arange(T)[None] + offset) % L  # step_count at each step
    done = step == L - 1
    obs = torch.randn(N, T, 18, generator=g)
    return TensorDict(
        {
            "step_count": step[..., None],
            "observation": obs,
            "next": {
                "observation": obs + torch.randn(N, T, 18, generator=g) * 0.1,
                "done": done[..., None],
                "success": (torch.rand(N, T, 1, generator=g) < 0.5),
                "trapped": (torch.rand(N, T, 1, generator=g) < 0.3),
                "touching": (torch.rand(N, T, 1, generator=g) < 0.05),
            },
        },
        [N, T],
    )


def naive(td):
    out = {"success": [], "trapped": [], "touch_rate": [], "cube_moved": []}
    N, T = td.shape
    for n in range(N):
        start = None
        for t in range(T):
            if td["step_count"][n, t, 0] == 0:
                start = t
            if td["next", "done"][n, t, 0]:  # every ending episode: its last step suffices
                out["success"].append(float(td["next", "success"][n, t, 0]))
                out["trapped"].append(float(td["next", "trapped"][n, t, 0]))
            if td["next", "done"][n, t, 0] and start is not None:  # the whole episode
                out["touch_rate"].append(float(td["next", "touching"][n, start : t + 1].any()))
                a = td["observation"][n, start, 6:9].numpy()
                b = td["next", "observation"][n, t, 6:9].numpy()
                out["cube_moved"].append(float(np.linalg.norm(b - a)))
                start = None
    return {k: np.mean(v) if v else math.nan for k, v in out.items()}


def test_episode_outcomes_match_a_loop_over_the_episodes():
    for seed in range(5):
        td = rollout(seed)
        ours, reference = episode_outcomes(td, prefix="eval_"), naive(td)
        assert set(ours) == {f"eval_{k}" for k in reference}
        for key, value in reference.items():
            assert ours[f"eval_{key}"] == np.float32(value) or math.isclose(
                ours[f"eval_{key}"], value, rel_tol=1e-6
            ), (seed, key)


def test_only_the_task_s_outcomes_and_nan_without_a_complete_episode():
    td = rollout().exclude(("next", "trapped"), ("next", "touching"))
    assert set(episode_outcomes(td)) == {"success"}
    short = rollout(T=3, L=7)
    short["step_count"] = short["step_count"] + 1  # every row begun before the rollout
    short["next", "done"] = torch.zeros_like(short["next", "done"])
    assert all(math.isnan(v) for v in episode_outcomes(short).values())
    # Episodes that began before the rollout still count for success (not for touches).
    cut = rollout(T=3, L=7)
    cut["step_count"] = torch.full_like(cut["step_count"], 5)
    cut["next", "done"] = torch.ones_like(cut["next", "done"])
    out = episode_outcomes(cut)
    assert not math.isnan(out["success"]) and math.isnan(out["touch_rate"])


def test_signal_by_place_against_a_loop_over_steps():
    from torchrl_varcur.trainers.outcomes import signal_by_place

    td = rollout(seed=3)
    assert signal_by_place(td) == {}  # no signal: nothing to report
    td["variance_bonus"] = torch.rand(td.shape, generator=torch.Generator().manual_seed(1))
    got = signal_by_place(td)
    places = {"decoy": [], "goal": [], "elsewhere": []}
    N, T = td.shape
    for n in range(N):
        for t in range(T):
            b = float(td["variance_bonus"][n, t])
            if td["next", "trapped"][n, t, 0]:  # at the decoy (it wins over the goal)
                places["decoy"].append(b)
            elif td["next", "success"][n, t, 0]:
                places["goal"].append(b)
            else:
                places["elsewhere"].append(b)
    for place, values in places.items():
        assert len(values) > 0
        assert math.isclose(got[f"variance_bonus_{place}"], np.mean(values), rel_tol=1e-12)
    del td["next", "trapped"]  # a task without a decoy
    assert signal_by_place(td) == {}


def test_signal_magnitude_before_and_after_bonus_norm_by_hand():
    from torchrl_varcur.trainers.outcomes import signal_magnitude

    td = rollout(seed=3)
    bonus = torch.zeros(td.shape)
    bonus[0, :3] = torch.tensor([-1.0, 2.0, -3.0])
    td["variance_bonus"] = bonus
    assert signal_magnitude(td) == {}  # no bonus_norm: the loss logs the signal's mean
    td["variance_bonus_raw"] = 4 * td["variance_bonus"]
    got = signal_magnitude(td)
    n = td.numel()
    assert math.isclose(got["variance_bonus_abs_mean"], 6.0 / n, rel_tol=1e-12)
    assert math.isclose(got["variance_bonus_raw_abs_mean"], 24.0 / n, rel_tol=1e-12)


def test_a_bonus_norm_run_logs_its_signal_before_and_after_it(tmp_path):
    # through the trainer, from the rollout the loss sees (the raw signal is kept beside it)
    from tests.test_trainer import make_cfg
    from torchrl_varcur.trainers import VarianceTrainer

    cfg = make_cfg("variant=tv", "form.bonus_norm=running_std")
    trainer = VarianceTrainer(cfg, tmp_path)
    trainer.fit()
    for row in trainer.metrics.rows:
        raw, normed = row["variance_bonus_raw_abs_mean"], row["variance_bonus_abs_mean"]
        assert raw > 0 and normed > 0 and raw != normed
