"""TorchRL's PPO-on-MuJoCo recipe with the reward-variance loss swapped in.

A port of ``sota-implementations/ppo/ppo_mujoco.py`` and its ``utils_mujoco.py`` (TorchRL,
main as of 2026-08; Schulman et al. 2017's settings, ``config_mujoco.yaml``) written here: a
``GymEnv`` with ``VecNorm(decay=0.99999, eps=1e-2)`` and observation clipping, TanhNormal
policy and value MLPs with orthogonal init (gains 1.0 and 0.01), a ``Collector``, a
replay buffer sampling minibatches without replacement, GAE recomputed at every epoch
(``average_gae=False``; ``normalize_advantage=True`` z-scores each minibatch inside the
loss), Adam per network grouped with ``group_optimizers``, the learning rate annealed
linearly to 0, a test env evaluated every ``test_interval`` frames, TorchRL's logger.

Every line that differs from the recipe ends in a ``pack:`` comment: ``was <the recipe's
line>`` where it replaces one, ``new`` where it adds one. Those lines are the README's
snippet. ``tests/test_loss.py`` undoes them and checks that what is left is a plain
``ClipPPOLoss`` script with the recipe's GAE and loss sum, and trains the port; TorchRL does
not ship the recipe, so the rest of the port was compared with the recipe's text by hand
(pytorch/rl main, 2026-12-17): its logger keeps the recipe's metrics but the timers. Without a signal (``variant=original``)
the loss is ``ClipPPOLoss``, so a result compares with TorchRL's published baseline.

The value estimator is GAE with the variance step: ``data["advantage"]`` stays plain GAE,
the signal sigma_hat lands in ``data["variance_bonus"]``, and the loss adds
``c3 * sigma_hat * factor`` to each minibatch's advantage after z-scoring it.

Usage: ``python examples/ppo_mujoco.py [--variant evad] [--frames 1000000]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import warnings

import torch
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import (
    ClipTransform,
    DoubleToFloat,
    ExplorationType,
    GymEnv,
    RewardSum,
    StepCounter,
    TransformedEnv,
    VecNorm,
    set_exploration_type,
)
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.record.loggers import get_logger

# isort: off
from torchrl.objectives import ValueEstimators, group_optimizers  # pack: was from torchrl.objectives import ClipPPOLoss, group_optimizers; from torchrl.objectives.value import GAE  # fmt: skip
# isort: on

from torchrl_varcur.objectives import ClipPPOVarianceLoss  # pack: new


@dataclasses.dataclass
class Config:
    """``config_mujoco.yaml``'s values (HalfCheetah-v5: gymnasium 1.x has no v4)."""

    env_name: str = "HalfCheetah-v5"
    frames_per_batch: int = 2048
    total_frames: int = 1_000_000
    test_interval: int = 1_000_000
    num_test_episodes: int = 5
    lr: float = 3e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    mini_batch_size: int = 64
    ppo_epochs: int = 10
    gae_lambda: float = 0.95
    clip_epsilon: float = 0.2
    anneal_clip_epsilon: bool = False
    critic_coeff: float = 0.25
    entropy_coeff: float = 0.0
    loss_critic_type: str = "l2"
    logger_backend: str = "csv"  # the recipe's default is wandb; "" for none
    log_dir: str = "outputs/ppo_mujoco"
    variant: str = "evad"  # pack: new


def make_env(env_name: str) -> TransformedEnv:
    """The MuJoCo env with the recipe's transforms."""
    env = TransformedEnv(GymEnv(env_name))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # VecNorm's deprecation notice
        env.append_transform(VecNorm(in_keys=["observation"], decay=0.99999, eps=1e-2))
    env.append_transform(ClipTransform(in_keys=["observation"], low=-10, high=10))
    env.append_transform(RewardSum())
    env.append_transform(StepCounter())
    env.append_transform(DoubleToFloat(in_keys=["observation"]))
    return env


def make_ppo_models(env) -> tuple[ProbabilisticActor, ValueOperator]:
    """64-64 tanh policy (TanhNormal, state-independent scale) and value MLPs, orthogonal
    weights (policy gain 1.0, value gain 0.01) and zero biases."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    spec = env.action_spec_unbatched
    policy_mlp = MLP(obs_dim, spec.shape[-1], num_cells=[64, 64], activation_class=torch.nn.Tanh)
    value_mlp = MLP(obs_dim, 1, num_cells=[64, 64], activation_class=torch.nn.Tanh)
    for mlp, gain in ((policy_mlp, 1.0), (value_mlp, 0.01)):
        for layer in mlp.modules():
            if isinstance(layer, torch.nn.Linear):
                torch.nn.init.orthogonal_(layer.weight, gain)
                layer.bias.data.zero_()
    policy = torch.nn.Sequential(
        policy_mlp, AddStateIndependentNormalScale(spec.shape[-1], scale_lb=1e-8)
    )
    actor = ProbabilisticActor(
        TensorDictModule(policy, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=env.full_action_spec_unbatched,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high, "tanh_loc": False},
        return_log_prob=True,
        default_interaction_type=ExplorationType.RANDOM,
    )
    critic = ValueOperator(value_mlp, in_keys=["observation"])
    return actor, critic


def eval_model(actor, test_env, num_episodes: int) -> float:
    """Mean return of ``num_episodes`` episodes of the deterministic policy."""
    returns = []
    for _ in range(num_episodes):
        td = test_env.rollout(10_000_000, actor, auto_reset=True, break_when_any_done=True)
        done = td["next", "done"]
        returns.append(td["next", "episode_reward"][done].mean().item())
    return sum(returns) / len(returns)


def train(cfg: Config, log=print):
    """The recipe's loop; returns the loss module (it holds every network) and the optimiser."""
    actor, critic = make_ppo_models(make_env(cfg.env_name))
    collector = Collector(
        make_env(cfg.env_name),
        actor,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames,
        max_frames_per_traj=-1,
    )
    data_buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=cfg.mini_batch_size,
    )
    # fmt: off
    loss_module = ClipPPOVarianceLoss.from_variant(  # pack: was loss_module = ClipPPOLoss(
        cfg.variant,  # pack: new
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=cfg.clip_epsilon,
        loss_critic_type=cfg.loss_critic_type,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.critic_coeff,
        normalize_advantage=True,
    )
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.gae_lambda, average_gae=False)  # pack: new
    adv_module = loss_module.value_estimator  # pack: was adv_module = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    actor_optim = torch.optim.Adam(actor.parameters(), lr=torch.tensor(cfg.lr), eps=1e-5)
    critic_optim = torch.optim.Adam(critic.parameters(), lr=torch.tensor(cfg.lr), eps=1e-5)
    signal_optims = [torch.optim.Adam(net.parameters(), lr=torch.tensor(cfg.lr), eps=1e-5) for net in [loss_module.variance_network] if net is not None]  # pack: new
    optim = group_optimizers(actor_optim, critic_optim, *signal_optims)  # pack: was optim = group_optimizers(actor_optim, critic_optim)
    # fmt: on
    logger = None
    if cfg.logger_backend:
        logger = get_logger(cfg.logger_backend, logger_name=cfg.log_dir, experiment_name="ppo")
    test_env = make_env(cfg.env_name)
    test_env.eval()

    num_mini_batches = cfg.frames_per_batch // cfg.mini_batch_size
    total_network_updates = (
        (cfg.total_frames // cfg.frames_per_batch) * cfg.ppo_epochs * num_mini_batches
    )
    num_network_updates = 0
    collected_frames = 0
    for i, data in enumerate(collector):
        metrics = {}
        frames_in_batch = data.numel()
        collected_frames += frames_in_batch
        episode_rewards = data["next", "episode_reward"][data["next", "done"]]
        if len(episode_rewards):
            episode_length = data["next", "step_count"][data["next", "done"]]
            metrics["train/reward"] = episode_rewards.mean().item()
            metrics["train/episode_length"] = episode_length.sum().item() / len(episode_length)
        losses = []
        for _ in range(cfg.ppo_epochs):
            with torch.no_grad():
                data = adv_module(data)
            data_buffer.extend(data.reshape(-1))
            for batch in data_buffer:
                alpha = 1.0
                if cfg.anneal_lr:
                    alpha = max(1 - num_network_updates / total_network_updates, 0.0)
                    for group in optim.param_groups:
                        group["lr"] = cfg.lr * alpha
                if cfg.anneal_clip_epsilon:
                    loss_module.clip_epsilon.copy_(cfg.clip_epsilon * alpha)
                num_network_updates += 1
                loss = loss_module(batch)
                total_loss = sum(v for k, v in loss.items() if k.startswith("loss_"))  # pack: was total_loss = loss["loss_critic"] + loss["loss_objective"] + loss["loss_entropy"]  # fmt: skip
                optim.zero_grad(set_to_none=True)
                total_loss.backward()
                optim.step()
                losses.append(loss.detach())
        for key in ("loss_critic", "loss_objective", "loss_entropy"):
            metrics[f"train/{key}"] = torch.stack([x[key] for x in losses]).mean().item()
        metrics["train/variance_bonus_mean"] = torch.stack([x.get("variance_bonus_mean", torch.tensor(float("nan"))) for x in losses]).mean().item()  # pack: new  # fmt: skip
        metrics["train/lr"] = alpha * cfg.lr
        metrics["train/clip_epsilon"] = (
            alpha * cfg.clip_epsilon if cfg.anneal_clip_epsilon else cfg.clip_epsilon
        )
        previous = ((i - 1) * frames_in_batch) // cfg.test_interval
        current = (i * frames_in_batch) // cfg.test_interval
        if (i >= 1 and previous < current) or collected_frames >= cfg.total_frames:
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                actor.eval()
                metrics["eval/reward"] = eval_model(actor, test_env, cfg.num_test_episodes)
                actor.train()
        if logger is not None:
            logger.log_metrics(metrics, collected_frames)
        log(f"iter {i:4d}  frames {collected_frames:8d}  {metrics}")
        collector.update_policy_weights_()
    collector.shutdown()
    return loss_module, optim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variant", default=Config.variant)  # pack: new
    parser.add_argument("--frames", type=int, default=Config.total_frames)
    parser.add_argument("--env", default=Config.env_name)
    args = parser.parse_args()
    train(Config(env_name=args.env, total_frames=args.frames, variant=args.variant))


if __name__ == "__main__":
    main()
