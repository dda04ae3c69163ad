"""RND as a signal (spec section 10): TorchRL's ``RNDTransform`` and ``RNDLoss``, wired in.

Burda et al. (2018): the intrinsic reward is the error of a trained predictor on a fixed
random network's embedding of the observation (observation- and reward-normalised).
TorchRL ships both halves: :class:`~torchrl.envs.transforms.RNDTransform` writes
``("next", "intrinsic_reward")`` at every env step, :class:`~torchrl.objectives.RNDLoss`
trains the predictor. :class:`RNDBonus` hands the intrinsic reward to the variance step as
its ``sigma_hat`` (entering the reward, ``r' = r + c_int r_int``) and the predictor's loss
to ``ClipPPOVarianceLoss`` as ``loss_variance_net``, so that the one trainer, its optimiser,
checkpoints and sweeps serve RND as they serve the thesis' signals.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.envs.transforms import RNDTransform
from torchrl.envs.transforms.rnd import RunningMeanStd
from torchrl.modules import MLP
from torchrl.objectives import RNDLoss

from torchrl_varcur.variance.estimators import VarianceSignal

__all__ = ["EagerRNDTransform", "RNDBonus", "RNDPredictorLoss", "make_rnd"]


class EagerRNDTransform(RNDTransform):
    """TorchRL's ``RNDTransform`` with its running statistics built at construction and
    updated whenever ``update_stats`` is set.

    Why a subclass (torchrl 0.15):

    * ``RNDTransform`` creates its observation and reward statistics lazily, at the first env
      step, so an ``RNDLoss`` built beside it (before any step) receives ``obs_rms=None`` and
      trains the predictor on raw observations while the transform feeds it normalised ones.
      Knowing the observation size up front, this subclass builds them at once, so
      ``RNDLoss(obs_rms=transform.obs_rms)`` shares the very statistics the transform updates
      (and a checkpoint holds them from cycle 0);
    * it updates them only in ``training`` mode, and the module mode is shared with every
      other transform: ``TransformedEnv(env, transform)``, ``env.append_transform`` and
      ``Compose.append`` call ``eval()`` on what they receive (so statistics never update
      unless the user calls ``env.train()``, which switches every transform of the env at
      once), and any later ``eval()`` stops them silently. Here ``update_stats`` (default
      True) decides instead.

    The intrinsic reward itself is ``RNDTransform``'s.
    """

    def __init__(
        self, target_network, predictor_network, obs_features: int, *, update_stats=True, **kw
    ):
        super().__init__(target_network, predictor_network, **kw)
        self._maybe_init_rms(torch.zeros(int(obs_features)))
        self.update_stats = bool(update_stats)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        training = self.training
        self.training = self.update_stats  # what RNDTransform reads to update its statistics
        try:
            return super()._step(tensordict, next_tensordict)
        finally:
            self.training = training


class RNDPredictorLoss(RNDLoss):
    """TorchRL's ``RNDLoss`` with declared ``in_keys`` and a random stream of its own.

    Why a subclass (torchrl 0.15):

    * ``RNDLoss`` defines ``out_keys`` but no ``in_keys``, so ``repr()`` of it (and of any
      module holding it) raises ``AttributeError``, and key selection cannot see what it
      reads;
    * it draws its ``update_fraction`` mask with ``torch.rand`` from torch's global stream,
      which the trainer's minibatch shuffles and action sampling also draw from: a run with
      RND would shift every later draw, and under the objective placement would not train
      like ``original``. Here the mask comes from a generator state of its own (seeded with
      ``seed``, saved in the state dict), so adding RND leaves the global stream alone.

    The loss itself is ``RNDLoss``'s.
    """

    def __init__(self, *args, seed: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        self._rng_state = torch.Generator().manual_seed(int(seed)).get_state()

    @property
    def in_keys(self) -> list:
        return [self.tensor_keys.observation]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        with torch.random.fork_rng(devices=[]):  # the global CPU state is restored after
            torch.set_rng_state(self._rng_state)
            out = super().forward(tensordict)
            self._rng_state = torch.get_rng_state()
        return out

    def get_extra_state(self):
        return {"rng_state": self._rng_state}

    def set_extra_state(self, state) -> None:
        self._rng_state = state["rng_state"]


def _embedding_net(in_features: int, num_cells, embedding: int) -> nn.Module:
    return MLP(
        in_features=in_features,
        out_features=embedding,
        num_cells=list(num_cells),
        activation_class=nn.ReLU,
    )


def make_rnd(
    in_key: NestedKey,
    in_features: int,
    *,
    num_cells=(64, 64),
    embedding: int = 64,
    seed: int = 0,
    update_fraction: float = 0.25,
) -> tuple[EagerRNDTransform, RNDPredictorLoss]:
    """The env transform and the predictor's loss of RND, sharing networks and statistics.

    Target and predictor are ``num_cells`` ReLU MLPs to an ``embedding``-sized output, drawn
    from a generator seeded with ``seed`` (torch's global stream is untouched). The transform
    reads ``in_key`` of the next observation; the loss reads ``("next", in_key)`` and keeps
    RND's ``update_fraction`` (25 %) of each minibatch, drawn from a stream of its own.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        target = _embedding_net(in_features, num_cells, embedding)
        predictor = _embedding_net(in_features, num_cells, embedding)
    transform = EagerRNDTransform(
        target, predictor, in_features, in_keys=[in_key], out_keys=["intrinsic_reward"]
    )
    loss = RNDPredictorLoss(
        predictor,
        target,
        obs_rms=transform.obs_rms,
        obs_clip=transform.obs_clip,
        update_fraction=update_fraction,
        seed=seed,
    )
    loss.set_keys(observation=("next", in_key))
    return transform, loss


class RNDBonus(VarianceSignal):
    """RND's intrinsic reward as ``sigma_hat``, with TorchRL's ``RNDLoss`` as the network's loss.

    ``sigma_hat_t = r_int`` at ``("next", "intrinsic_reward")``, written by an
    ``RNDTransform`` during collection (with the predictor as it was then, as in RND).
    :meth:`network_loss` is ``RNDLoss``'s (its masked mean over the minibatch, broadcast to
    the batch so that the loss's mean reduction returns it unchanged: the PPO loss must use
    ``reduction="mean"``).

    Args:
        rnd_loss (RNDLoss): the predictor's loss, sharing networks with the env's transform
            (see :func:`make_rnd`).
    """

    needs_time = False

    @dataclass
    class _AcceptedKeys(VarianceSignal._AcceptedKeys):
        """Adds ``intrinsic_reward`` (read under ``"next"``)."""

        intrinsic_reward: NestedKey = "intrinsic_reward"

    default_keys = _AcceptedKeys

    def __init__(self, rnd_loss: RNDLoss, **kwargs):
        if not isinstance(rnd_loss, RNDLoss):
            raise TypeError(f"rnd_loss must be a torchrl RNDLoss, got {type(rnd_loss).__name__}")
        if rnd_loss.obs_rms is None:
            warnings.warn(
                "rnd_loss has no obs_rms: the predictor trains on raw observations; if the "
                "RNDTransform normalises them (its default), the two disagree. make_rnd "
                "builds a pair that shares the statistics",
                stacklevel=2,
            )
        super().__init__(**kwargs)
        self.rnd_loss = rnd_loss

    @property
    def network(self) -> nn.Module:
        return self.rnd_loss.predictor_network

    @property
    def obs_rms(self) -> RunningMeanStd | None:
        """The observation statistics the predictor's inputs are normalised with."""
        return self.rnd_loss.obs_rms

    @property
    def in_keys(self) -> list:
        return [
            *super().in_keys,
            ("next", self._tensor_keys.intrinsic_reward),
            self.rnd_loss.tensor_keys.observation,
        ]

    def signal(self, tensordict, reward, done, terminated, time_dim):
        key = ("next", self._tensor_keys.intrinsic_reward)
        intrinsic = tensordict.get(key, None)
        if intrinsic is None:
            raise KeyError(
                f"RNDBonus needs {key!r}: collect with the RNDTransform of make_rnd in the env"
            )
        return {self._tensor_keys.variance_bonus: intrinsic.to(reward.dtype)}

    def network_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``RNDLoss``'s predictor loss, shaped like the reward."""
        loss = self.rnd_loss(tensordict).get("loss_predictor")
        shape = tensordict.get(("next", self._tensor_keys.reward)).shape
        return loss.expand(shape)
