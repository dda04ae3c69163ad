"""A stock TorchRL PPO on Pendulum-v1 with ``ClipPPOVarianceLoss`` swapped in for ``ClipPPOLoss``.

Written the way TorchRL's own PPO example is: GymEnv + transforms, a ``Collector``, the
loss's value estimator (GAE), a replay buffer for minibatches, Adam. The only changes for the
variance term are the loss constructor; ``loss.value_estimator`` is GAE with the variance
step around it. For ``--variant rnd``, TorchRL's ``RNDTransform`` goes into the env and its
``RNDLoss`` into the loss (``make_rnd`` builds the pair, sharing networks and statistics).

Usage: ``python examples/custom_pipeline.py [--variant evad] [--iterations 20]``.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import Compose, DoubleToFloat, GymEnv, StepCounter, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ValueEstimators

from torchrl_varcur.objectives import VARIANTS, ClipPPOVarianceLoss
from torchrl_varcur.variance.rnd import make_rnd


def make_actor_critic(obs_dim: int, act_dim: int, low, high):
    actor_net = torch.nn.Sequential(
        MLP(obs_dim, 2 * act_dim, num_cells=[64, 64]), NormalParamExtractor()
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=True,
    )
    critic = ValueOperator(MLP(obs_dim, 1, num_cells=[64, 64]), in_keys=["observation"])
    return actor, critic


def run(
    variant="evad",
    form="effective",
    iterations=20,
    frames_per_batch=400,
    seed=0,
    epochs=4,
    log=print,
):
    """Trains for ``iterations`` collections; returns ``(actor, per-iteration mean rewards)``."""
    torch.manual_seed(seed)
    env = TransformedEnv(GymEnv("Pendulum-v1"), Compose(DoubleToFloat(), StepCounter()))
    env.set_seed(seed)
    spec = env.action_spec
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor, critic = make_actor_critic(obs_dim, spec.shape[-1], spec.low, spec.high)
    extra = {}
    if VARIANTS[variant].signal == "rnd":
        # RND: the transform writes ("next", "intrinsic_reward"); its loss trains the predictor.
        rnd_transform, extra["rnd_loss"] = make_rnd("observation", obs_dim, seed=seed)
        env.append_transform(rnd_transform)
    # The one-line swap: ClipPPOLoss(actor, critic, ...) -> ClipPPOVarianceLoss.from_variant(...)
    loss = ClipPPOVarianceLoss.from_variant(
        variant,
        actor,
        critic,
        form=form,
        seed=seed,
        clip_epsilon=0.2,
        critic_coeff=0.5,
        normalize_advantage=True,
        **extra,
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * iterations,
        auto_register_policy_transforms=True,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=64,
    )
    rewards = []
    for i, rollout in enumerate(collector):
        # The env's reward, before the value estimator shapes it (placement=reward, RND).
        rewards.append(rollout["next", "reward"].mean().item())
        loss.value_estimator(rollout)  # GAE and sigma_hat, once per rollout
        buffer.extend(rollout.reshape(-1))
        for _ in range(epochs):
            for batch in buffer:
                terms = loss(batch)
                total = sum(v for k, v in terms.items() if k.startswith("loss_"))
                optim.zero_grad()
                total.backward()
                optim.step()
        log(
            f"iter {i:3d}  reward {rewards[-1]:8.3f}  variance_bonus {terms.get('variance_bonus_mean', torch.nan):.4f}"
        )
    collector.shutdown()
    return actor, rewards


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variant", default="evad")
    parser.add_argument("--form", default="effective")
    parser.add_argument("--iterations", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    run(args.variant, args.form, args.iterations, seed=args.seed)


if __name__ == "__main__":
    main()
