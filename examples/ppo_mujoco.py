"""TorchRL's PPO-on-MuJoCo recipe (``sota-implementations/ppo/ppo_mujoco.py``) with the pack swapped in.

The structure is TorchRL's: ``GymEnv("HalfCheetah-v5")`` with VecNorm, a ``Collector``, a
replay buffer sampling minibatches without replacement, one optimiser per network grouped
with ``group_optimizers``, and the advantage recomputed at every epoch. The lines that
change for the variance term are marked ``# pack:``; they are the README's snippet.

Usage: ``python examples/ppo_mujoco.py [--variant evad] [--frames 100000]``.
"""

from __future__ import annotations

import argparse
import warnings

import torch
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import (
    ClipTransform,
    DoubleToFloat,
    GymEnv,
    RewardSum,
    StepCounter,
    TransformedEnv,
    VecNorm,
)
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ValueEstimators, group_optimizers

from torchrl_varcur.objectives import ClipPPOVarianceLoss


def make_env(name: str = "HalfCheetah-v5", seed: int = 0) -> TransformedEnv:
    """The MuJoCo env with TorchRL's PPO transforms (normalised, clipped observations)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # VecNorm's deprecation notice
        env = TransformedEnv(GymEnv(name), VecNorm(in_keys=["observation"], decay=0.99999))
    env.append_transform(ClipTransform(in_keys=["observation"], low=-10, high=10))
    env.append_transform(RewardSum())
    env.append_transform(StepCounter())
    env.append_transform(DoubleToFloat(in_keys=["observation"]))
    env.set_seed(seed)
    return env


def make_models(env) -> tuple[ProbabilisticActor, ValueOperator]:
    """64-64 tanh policy (TanhNormal, state-independent scale) and value networks."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    spec = env.action_spec
    policy_net = torch.nn.Sequential(
        MLP(obs_dim, spec.shape[-1], num_cells=[64, 64], activation_class=torch.nn.Tanh),
        AddStateIndependentNormalScale(spec.shape[-1], scale_lb=1e-8),
    )
    actor = ProbabilisticActor(
        TensorDictModule(policy_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=True,
    )
    critic = ValueOperator(
        MLP(obs_dim, 1, num_cells=[64, 64], activation_class=torch.nn.Tanh),
        in_keys=["observation"],
    )
    return actor, critic


def train(
    variant: str = "evad",
    total_frames: int = 100_000,
    frames_per_batch: int = 2048,
    mini_batch_size: int = 64,
    ppo_epochs: int = 10,
    lr: float = 3e-4,
    seed: int = 0,
    log=print,
):
    """PPO on HalfCheetah-v5 with ``variant``; returns the loss module (it holds every network)
    and the grouped optimiser."""
    torch.manual_seed(seed)
    env = make_env(seed=seed)
    actor, critic = make_models(env)
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        auto_register_policy_transforms=True,
    )
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=mini_batch_size,
    )
    # pack: the loss, its value estimator, and an optimiser for the signal's own network.
    loss_module = ClipPPOVarianceLoss.from_variant(  # was ClipPPOLoss(actor_network=actor, ...)
        variant,
        actor_network=actor,
        critic_network=critic,
        seed=seed,
        clip_epsilon=0.2,
        loss_critic_type="l2",
        entropy_coeff=0.0,
        critic_coeff=0.25,
        normalize_advantage=True,
    )
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    adv_module = loss_module.value_estimator  # was GAE(...): GAE with the variance step
    optims = [
        torch.optim.Adam(actor.parameters(), lr=lr, eps=1e-5),
        torch.optim.Adam(critic.parameters(), lr=lr, eps=1e-5),
    ]
    if loss_module.variance_network is not None:  # pack: EV's network, trained by loss_variance_net
        optims.append(torch.optim.Adam(loss_module.variance_network.parameters(), lr=lr))
    optim = group_optimizers(*optims)

    collected = 0
    for i, data in enumerate(collector):
        collected += data.numel()
        for _ in range(ppo_epochs):
            adv_module(data)  # advantage and sigma_hat follow the networks, epoch by epoch
            buffer.extend(data.reshape(-1))
            for batch in buffer:
                loss = loss_module(batch)
                # pack: every loss_* term, so that loss_variance(_net) are not left out
                total = sum(v for k, v in loss.items() if k.startswith("loss_"))
                optim.zero_grad(set_to_none=True)
                total.backward()
                optim.step()
        done = data["next", "done"]
        episodes = data["next", "episode_reward"][done]
        log(
            f"iter {i:4d}  frames {collected:8d}  "
            f"reward {episodes.mean().item() if episodes.numel() else float('nan'):9.2f}  "
            f"variance_bonus {loss.get('variance_bonus_mean', torch.tensor(float('nan'))).item():.4f}"
        )
    collector.shutdown()
    return loss_module, optim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variant", default="evad")
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    train(args.variant, total_frames=args.frames, seed=args.seed)


if __name__ == "__main__":
    main()
