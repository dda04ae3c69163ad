"""The training and evaluation envs: the batched Panda env with TorchRL transforms (spec section 7)."""

from __future__ import annotations

import warnings

from torchrl.envs import (
    CatTensors,
    ClipTransform,
    Compose,
    RewardSum,
    StepCounter,
    TransformedEnv,
    VecNormV2,
)

from torchrl_varcur.envs import make_env
from torchrl_varcur.envs.transforms import DiscountedReturnScaling

# VecNormV2 warns, at every (re)attachment, that batched containers are experimental. Our
# batch is [num_envs] and reduce_batch_dims pools it into one set of statistics, which
# tests/test_trainer.py exercises; the warning would otherwise repeat in every run.
warnings.filterwarnings(
    "ignore", message="Support of VecNormV2 for containers with non-empty batch-size"
)

POLICY_INPUT = "policy_input"
EPISODE_REWARD = "episode_reward"
OBS_CLIP = 10.0


def make_transformed_env(
    name: str,
    num_envs: int,
    seed: int,
    *,
    obs_norm: bool = True,
    reward_scaling: bool = True,
    gamma: float = 0.99,
    num_threads: int = 1,
) -> TransformedEnv:
    """``make_env`` + StepCounter, RewardSum (raw episode return), the policy input
    ``observation ++ desired_goal``, running normalisation clipped to +-10, and reward
    scaling by the discounted-return std (after RewardSum, so metrics stay raw).
    """
    transforms = [
        StepCounter(),
        RewardSum(in_keys=["reward"], out_keys=[EPISODE_REWARD]),
        CatTensors(["observation", "desired_goal"], POLICY_INPUT, del_keys=False),
    ]
    if obs_norm:
        transforms.append(VecNormV2(in_keys=[POLICY_INPUT], decay=1.0, reduce_batch_dims=True))
        transforms.append(ClipTransform(in_keys=[POLICY_INPUT], low=-OBS_CLIP, high=OBS_CLIP))
    if reward_scaling:
        transforms.append(DiscountedReturnScaling(gamma))
    base = make_env(name, num_envs=num_envs, seed=seed, num_threads=num_threads)
    return TransformedEnv(base, Compose(*transforms))


def find_transform(env: TransformedEnv, cls):
    """The first transform of type ``cls`` in ``env`` (None if absent)."""
    for t in env.transform:
        if isinstance(t, cls):
            return t
    return None
