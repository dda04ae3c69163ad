"""A pack's update as one batched loss: every seed's ``ClipPPOVarianceLoss`` terms at once.

A pack of K seeds (spec section 12) can run TorchRL's loss under ``torch.vmap``, one seed's
parameters per row; vmap's batching rules then cost about 30 % of an 8-seed minibatch's
time, since the networks are small. :class:`PackedVarianceLoss` computes the same terms
without vmap: one copy of the loss whose ``nn.Linear`` layers are batched matrix products
on the seeds' stacked weights (:func:`~torchrl_varcur.modules.stacked.seed_batched_copy`),
on the ``[K, B]`` minibatch, with ``ClipPPOLoss``'s own pieces (the log-weight and its
distribution, the entropy and its weighting, the critic's distance and value clipping) and
every reduction taken per seed, so that each seed's losses, gradients and diagnostics (clip
fraction, KL, ESS, explained variance, the variance diagnostics) are those of its own loss
on its own rows. TorchRL's loss stays the reference: the tests compare each seed's terms and
gradients with its own ``ClipPPOVarianceLoss``, and the call below follows
``ClipPPOVarianceLoss.forward`` (and ``ClipPPOLoss.forward`` and ``PPOLoss.loss_critic``
under it) step by step, for a batch whose advantage was estimated per seed beforehand.

Losses outside what it covers are refused with the reason (:func:`packed_loss_unsupported`);
the pack then keeps the vmapped loss.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.modules.distributions.utils import has_analytic_entropy
from torchrl.objectives.utils import distance_loss

from torchrl_varcur.modules.stacked import (
    bind_stacked,
    row_linears,
    seed_batched_copy,
    stack_parameters,
)
from torchrl_varcur.objectives.ppo_variance import ClipPPOVarianceLoss
from torchrl_varcur.variance.functional import away_from_zero, batch_mean, variance_term
from torchrl_varcur.variance.rnd import RNDBonus


def seed_mean(x: torch.Tensor) -> torch.Tensor:
    """Each seed's mean of ``x [K, ...]``: ``[K]`` (the single run's ``reduction="mean"``)."""
    return x.reshape(x.shape[0], -1).mean(1)


def packed_loss_unsupported(loss: nn.Module) -> str | None:
    """Why ``loss`` cannot run as a :class:`PackedVarianceLoss` (None if it can)."""
    if type(loss) is not ClipPPOVarianceLoss:
        return f"{type(loss).__name__} is not ClipPPOVarianceLoss, whose forward it mirrors"
    reasons = {
        f"reduction={loss.reduction!r} (the packed terms are each seed's mean)": (
            loss.reduction != "mean"
        ),
        "functional=True (parameter copies swapped in per call)": loss.functional,
        "normalize_advantage (a z-score over the minibatch)": loss.normalize_advantage,
        "advantage_norm (a running statistic updated in the loss)": (
            getattr(loss, "advantage_norm", None) is not None
        ),
        "delay_actor (a target policy)": loss.delay_actor,
        "per-head entropy coefficients": loss._entropy_coeff_map is not None,
        "RND's predictor loss (RNDLoss's one mean over the batch)": isinstance(
            loss.signal, RNDBonus
        ),
        "no critic": loss.critic_network is None,
    }
    for reason, applies in reasons.items():
        if applies:
            return reason
    return None


class PackedVarianceLoss:
    """Every seed's ``ClipPPOVarianceLoss`` terms on its own rows of a ``[K, B]`` minibatch,
    as batched matrix products on the seeds' stacked parameters.

    Args:
        losses: the K seeds' losses, built alike (the same configuration and buffers; each its
            own parameters).

    Called as ``packed(params, batch)`` with ``params`` the seeds' parameters stacked,
    ``[K, ...]`` and differentiable (a pack passes the views of its
    :class:`~torchrl_varcur.modules.stacked.StackedParameters`, whose leaves the gradient
    reaches; :func:`~torchrl_varcur.modules.stacked.stack_parameters` gives a stack whose
    gradient reaches each seed's own tensors) and ``batch`` ``[K, B]``; returns a ``[K]``
    TensorDict of the terms a seed's loss returns under ``reduction="mean"``, in its order.
    The loss's coefficients (clip range, c1, c2, c3, eps, ...) are read once, when it is
    built: they are the same for every seed of a pack and nothing changes them in training.
    """

    def __init__(self, losses: Sequence[ClipPPOVarianceLoss]):
        reason = packed_loss_unsupported(losses[0])
        if reason is not None:
            raise ValueError(f"this loss cannot run packed without vmap: {reason}")
        self.names = [name for name, _ in losses[0].named_parameters()]
        with torch.no_grad():  # the copy's shapes; every call binds the caller's stack
            stack = stack_parameters(losses, self.names).clone()
        self.loss = seed_batched_copy(losses[0], stack)
        self._layers = row_linears(self.loss)
        # One branch for every seed: ClipPPOLoss's finiteness check of the analytic entropy
        # would pool the seeds (a non-finite loss term stops its seed, as in the vmapped loss).
        self.loss.analytic_entropy_unchecked = True

    def __call__(self, params: TensorDictBase, tensordict: TensorDictBase) -> TensorDict:
        """``ClipPPOVarianceLoss.forward`` on ``[K, B]`` data with row ``k`` of ``params``
        for row ``k`` of the data, every reduction per seed."""
        bind_stacked(self._layers, params)
        loss = self.loss
        keys = loss.tensor_keys
        tensordict = tensordict.clone(False)
        num_seeds = tensordict.shape[0]
        masks = [k for k in loss._loss_mask_keys() if tensordict.get(k, None) is not None]
        if masks:
            raise ValueError(f"the packed loss takes no loss mask (the batch holds {masks})")
        advantage = tensordict.get(keys.advantage, None)
        if advantage is None:
            raise KeyError(
                f"{keys.advantage!r} is missing: a pack estimates the advantage per seed "
                "(loss.value_estimator on each seed's rollout) before its minibatches"
            )
        bonus = loss._bonus(tensordict)
        term = clamped = None
        surrogate = advantage
        if bonus is not None and loss.placement != "reward":
            term, clamped = variance_term(bonus, advantage, loss.division, loss.eps, seed_dims=1)
            if loss.placement == "advantage":
                surrogate = advantage + loss.variance_coeff * term
        out, ess, ratio = self._clipped_surrogate(tensordict, surrogate)
        if loss._has_critic:
            self._critic(tensordict, out)
        out.set("ESS", ess)
        out.set("max_ratio", ratio.reshape(num_seeds, -1).max(1).values)
        out.set("mean_ratio", seed_mean(ratio))
        loss_variance = torch.zeros_like(advantage)
        if bonus is not None:
            flat = bonus.reshape(num_seeds, -1)
            out.set("variance_bonus_mean", flat.mean(1))
            out.set("variance_bonus_std", flat.std(1) if flat.shape[1] > 1 else flat.sum(1) * 0)
            if loss.placement == "reward":
                out.set("variance_term_mean", loss.variance_coeff * flat.mean(1))
                out.set("division_clamped_frac", torch.zeros(num_seeds, device=bonus.device))
            else:
                out.set("variance_term_mean", loss.variance_coeff * seed_mean(term))
                out.set("division_clamped_frac", clamped)
                if loss.placement == "objective":
                    loss_variance = loss.objective_sign * loss.variance_coeff * term
        out.set("loss_variance", seed_mean(loss_variance))
        if loss.variance_network is not None:
            net_loss = loss.signal.network_loss(tensordict)
            if loss.network_loss_scale == "c3":
                net_loss = loss.variance_coeff * net_loss
                if loss.division != "none":
                    net_loss = net_loss / away_from_zero(batch_mean(advantage, 1), loss.eps)
            out.set("loss_variance_net", seed_mean(net_loss))
        return out

    def _clipped_surrogate(self, tensordict: TensorDictBase, advantage: torch.Tensor):
        # ClipPPOLoss.forward's surrogate, clip fraction, KL and entropy per seed; its ESS
        # and behaviour ratio (no gradient), which it reports after the critic's terms.
        loss = self.loss
        log_weight, dist, kl_approx, log_is_weight = loss._log_weight(
            tensordict, adv_shape=advantage.shape[:-1]
        )
        if loss.entropy_bonus and not has_analytic_entropy(dist):
            # ClipPPOLoss would estimate it by sampling, from one stream for every seed.
            raise ValueError(
                f"the packed loss needs an analytic entropy for its entropy bonus; "
                f"{type(dist).__name__} has none"
            )
        if log_weight.shape != advantage.shape:
            raise ValueError(
                f"log-weight {tuple(log_weight.shape)} against advantage "
                f"{tuple(advantage.shape)}: the packed loss handles one action head"
            )
        log_behav_weight = log_weight if log_is_weight is None else log_weight + log_is_weight
        with torch.no_grad():
            lw = log_behav_weight.squeeze(-1)  # [K, B]
            ess = (2 * lw.logsumexp(1) - (2 * lw).logsumexp(1)).exp() / lw.shape[1]
            ratio = log_behav_weight.exp()
        gain1 = log_behav_weight.exp() * advantage
        log_weight_clip = log_weight.clamp(*loss._clip_bounds)
        clip_fraction = seed_mean((log_weight_clip != log_weight).to(log_weight.dtype))
        if log_is_weight is not None:
            log_weight_clip = log_weight_clip + log_is_weight
        gain2 = log_weight_clip.exp() * advantage
        gain = torch.stack([gain1, gain2], -1).min(dim=-1).values
        out = TensorDict(
            {
                "loss_objective": seed_mean(-gain),
                "clip_fraction": clip_fraction,
                "kl_approx": seed_mean(kl_approx.detach()),
            },
            batch_size=[advantage.shape[0]],
        )
        if loss.entropy_bonus:
            entropy = loss._get_entropy(dist, adv_shape=advantage.shape[:-1])
            out.set("entropy", seed_mean(entropy.detach()))
            out.set("loss_entropy", seed_mean(loss._weighted_loss_entropy(entropy)))
        return out, ess, ratio

    def _critic(self, tensordict: TensorDictBase, out: TensorDict) -> None:
        # PPOLoss.loss_critic with its clip fraction and explained variance per seed.
        loss = self.loss
        keys = loss.tensor_keys
        if loss.separate_losses:
            tensordict = tensordict.detach()
        target_return = tensordict.get(keys.value_target)
        old_state_value = tensordict.get(keys.value) if loss.clip_value else None
        state_value = loss.critic_network(tensordict).get(keys.value)
        target_return, state_value, old_state_value = loss._critic_loss_inputs(
            target_return, state_value, old_state_value
        )
        loss_value = distance_loss(target_return, state_value, loss_function=loss.loss_critic_type)
        value_clip_fraction = None
        if loss.clip_value:
            pre_clipped = state_value - old_state_value
            clipped = pre_clipped.clamp(-loss.clip_value, loss.clip_value)
            with torch.no_grad():
                value_clip_fraction = seed_mean((pre_clipped != clipped).to(state_value.dtype))
            loss_value_clipped = distance_loss(
                target_return, old_state_value + clipped, loss_function=loss.loss_critic_type
            )
            loss_value = torch.maximum(loss_value, loss_value_clipped)
        out.set("loss_critic", seed_mean(loss.critic_coeff * loss_value))
        if value_clip_fraction is not None:
            out.set("value_clip_fraction", value_clip_fraction)
        if loss.log_explained_variance:
            with torch.no_grad():
                tgt, pred = target_return.detach(), state_value.detach()
                eps = torch.finfo(tgt.dtype).eps
                resid = torch.var(tgt - pred, correction=0, dim=1)
                total = torch.var(tgt, correction=0, dim=1)
                out.set("explained_variance", 1.0 - resid / (total + eps))


__all__ = ["PackedVarianceLoss", "packed_loss_unsupported", "seed_mean"]
