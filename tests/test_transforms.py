"""Running normalisers against naive references: NumPy moments and a per-step loop."""

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv

from torchrl_varcur.envs import make_env
from torchrl_varcur.envs.transforms import (
    DiscountedReturnScaling,
    RunningMoments,
    RunningObservationNorm,
)


@pytest.mark.parametrize("shape", [(), (3,)])
def test_running_moments_equal_numpy_over_the_concatenation(shape):
    rng = np.random.default_rng(0)
    moments = RunningMoments(shape)
    assert torch.equal(moments.std(1e-8), torch.ones(shape, dtype=torch.float64))
    seen = []
    for n in (1, 0, 7, 300, 2):
        batch = rng.normal(5.0, 3.0, (n, *shape))
        if n == 7:  # a float32 tensor, as a rollout's entries are
            batch = batch.astype(np.float32)
            moments.update(torch.from_numpy(batch))
        else:
            moments.update(batch)
        seen.append(batch)
    data = np.concatenate(seen).astype(np.float64)
    assert moments.count.item() == len(data)
    np.testing.assert_allclose(moments.mean.numpy(), data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(moments.m2.numpy(), ((data - data.mean(0)) ** 2).sum(0), rtol=1e-10)
    np.testing.assert_allclose(moments.std(1e-3).numpy(), np.sqrt(data.var(0) + 1e-3), rtol=1e-12)


def test_observation_norm_uses_the_moments_of_all_rollouts():
    norm = RunningObservationNorm((3,), in_keys=["x"], out_keys=["y"], eps=1e-6)
    rng = np.random.default_rng(1)
    rollouts = [rng.normal([0.0, 10.0, -2.0], [1.0, 0.1, 5.0], (64, 3)) for _ in range(3)]
    for r in rollouts:
        norm.update(torch.as_tensor(r))
    data = np.concatenate(rollouts)
    x = torch.as_tensor(rng.normal(size=(5, 3)), dtype=torch.float32)
    expected = (x.numpy() - data.mean(0)) / np.sqrt(data.var(0) + 1e-6)
    np.testing.assert_allclose(norm._apply_transform(x).numpy(), expected, rtol=1e-5, atol=1e-6)


def naive_return_scaling(rewards, dones, gamma, clip, eps):
    """Per-step loop: R_t = gamma R_{t-1} + r_t per copy, std over every R seen so far."""
    steps, copies = rewards.shape
    running, seen, out = np.zeros(copies), [], np.empty_like(rewards)
    for t in range(steps):
        running = gamma * running + rewards[t]
        seen.extend(running)
        std = np.sqrt(np.var(seen) + eps) if len(seen) >= 2 else 1.0
        out[t] = np.clip(rewards[t] / std, -clip, clip)
        running[dones[t]] = 0.0
    return out


def test_discounted_return_scaling_matches_a_per_step_loop():
    # 120 steps cross two episode ends (50 steps each): the returns restart with their copy.
    gamma, clip, eps = 0.9, 2.0, 1e-8
    scaled = TransformedEnv(
        make_env("PandaReachDense", num_envs=3, seed=4), DiscountedReturnScaling(gamma, clip=clip)
    )
    raw = make_env("PandaReachDense", num_envs=3, seed=4)
    actions = torch.rand(120, 3, 3) * 2 - 1

    def replay(env):
        steps = iter(actions)
        return env.rollout(120, lambda td: td.set("action", next(steps)), break_when_any_done=False)

    a, b = replay(scaled), replay(raw)
    rewards = b["next", "reward"][..., 0].double().numpy().T
    dones = b["next", "done"][..., 0].numpy().T
    assert dones[49].all() and dones[99].all()
    expected = naive_return_scaling(rewards, dones, gamma, clip, eps)
    got = a["next", "reward"][..., 0].double().numpy().T
    assert (np.abs(expected) == clip).any()  # the clip is exercised
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7)


def test_discounted_return_scaling_resumes_from_its_state_dict():
    env = TransformedEnv(make_env("PandaReachDense", num_envs=2, seed=0), DiscountedReturnScaling())
    env.rollout(30, break_when_any_done=False)
    state = env.transform.state_dict()
    copy = DiscountedReturnScaling()
    copy.load_state_dict(state)
    for key, value in state.items():
        assert torch.equal(copy.state_dict()[key], value), key
    assert copy.returns.shape == (2, 1) and copy.moments.count.item() == 60


def test_per_step_observation_norm_matches_a_naive_loop_and_leaves_resets_raw():
    # AngoraPy's normaliser: each step's new inputs are merged, then normalised with the
    # moments so far; an episode's first input is passed on raw.
    from torchrl.envs import TransformedEnv

    from torchrl_varcur.envs import make_env

    base = make_env("PandaReachDense", num_envs=3, seed=0)
    norm = RunningObservationNorm(
        (6,),
        in_keys=["observation"],
        out_keys=["normed"],
        eps=1e-8,
        update_every_step=True,
        raw_reset=True,
    )
    env = TransformedEnv(base, norm)
    td = env.rollout(120, break_when_any_done=False)  # crosses two auto-resets per copy
    raw = td["next", "observation"].double().numpy()  # [3, 120, 6]
    seen, expected = [], np.empty_like(raw)
    for t in range(raw.shape[1]):
        seen.extend(raw[:, t])
        data = np.asarray(seen)
        std = np.sqrt(data.var(0) + 1e-8) if len(data) >= 2 else np.ones(6)
        expected[:, t] = (raw[:, t] - data.mean(0)) / std
    np.testing.assert_allclose(td["next", "normed"].numpy(), expected, rtol=1e-4, atol=1e-4)
    # The first input of every episode (t = 0, 50, 100) is the raw reset observation.
    for t in (0, 50, 100):
        torch.testing.assert_close(td["normed"][:, t], td["observation"][:, t])
    assert not torch.equal(td["normed"][:, 1], td["observation"][:, 1])
