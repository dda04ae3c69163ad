"""The training and evaluation envs: the batched Panda env with TorchRL transforms (spec section 7)."""

from __future__ import annotations

from torchrl.envs import CatTensors, ClipTransform, Compose, RewardSum, StepCounter, TransformedEnv

from torchrl_varcur.envs import make_env
from torchrl_varcur.envs.transforms import DiscountedReturnScaling, RunningObservationNorm

POLICY_INPUT = "policy_input"
RAW_POLICY_INPUT = "policy_input_raw"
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
    obs_norm_every_step: bool = False,
    obs_norm_raw_reset: bool = False,
    task_kwargs: dict | None = None,
    pack=None,
) -> TransformedEnv:
    """``make_env`` + StepCounter, RewardSum (raw episode return), the policy input
    ``observation ++ desired_goal`` with running normalisation clipped to +-10, and reward
    scaling by the discounted-return std (after RewardSum, so episode returns stay raw).

    With ``obs_norm``, the raw input stays under ``"policy_input_raw"``: the trainer updates
    the :class:`RunningObservationNorm` from it after each rollout (or the normaliser itself
    at every step, ``obs_norm_every_step``; ``obs_norm_raw_reset`` leaves reset inputs raw).
    ``task_kwargs`` go to the task (the decoy's ``delta``, ...).

    ``pack=[s_0, ..., s_K-1]`` (then ``seed`` is ignored) makes a pack's env (spec section 12):
    ``batch_size=[K, num_envs]``, row ``k`` seeded as the single env of seed ``s_k``, with a
    normaliser and a reward scaler per row.
    """
    groups = None
    if pack is not None:
        groups, seed = len(pack), None
    base = make_env(
        name,
        num_envs=num_envs,
        seed=seed,
        num_threads=num_threads,
        pack=pack,
        **(task_kwargs or {}),
    )
    size = (
        base.observation_spec["observation"].shape[-1]
        + base.observation_spec["desired_goal"].shape[-1]
    )
    cat_to = RAW_POLICY_INPUT if obs_norm else POLICY_INPUT
    transforms = [
        StepCounter(),
        RewardSum(in_keys=["reward"], out_keys=[EPISODE_REWARD]),
        CatTensors(["observation", "desired_goal"], cat_to, del_keys=False),
    ]
    if obs_norm:
        transforms.append(
            RunningObservationNorm(
                (size,),
                in_keys=[RAW_POLICY_INPUT],
                out_keys=[POLICY_INPUT],
                update_every_step=obs_norm_every_step,
                raw_reset=obs_norm_raw_reset,
                groups=groups,
            )
        )
        transforms.append(ClipTransform(in_keys=[POLICY_INPUT], low=-OBS_CLIP, high=OBS_CLIP))
    if reward_scaling:
        transforms.append(DiscountedReturnScaling(gamma, groups=groups))
    return TransformedEnv(base, Compose(*transforms))


def find_transform(env: TransformedEnv, cls):
    """The first transform of type ``cls`` in ``env`` (None if absent)."""
    for t in env.transform:
        if isinstance(t, cls):
            return t
    return None
