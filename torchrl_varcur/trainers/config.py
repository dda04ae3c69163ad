"""Validation of the training config: every error is raised before any env is built."""

from __future__ import annotations

import math
from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf

from torchrl_varcur.envs.suite import EPISODE_STEPS, TASKS
from torchrl_varcur.modules.models import POLICIES
from torchrl_varcur.objectives.ppo_variance import NETWORK_LOSS_SCALES, PLACEMENTS
from torchrl_varcur.objectives.variants import FORMS, SIGNALS, VARIANTS
from torchrl_varcur.variance.estimators import COUNT_TARGETS
from torchrl_varcur.variance.functional import DIVISIONS

LOGGERS = ("csv", "tensorboard", "wandb", "none")


class ConfigError(ValueError):
    """A training config that cannot run; the message lists the valid choices."""


def _choice(value, choices, what):
    if value not in choices:
        raise ConfigError(
            f"unknown {what} {value!r}; valid choices: {sorted(c for c in choices if c is not None)}"
        )


def _positive_int(cfg, key, what=None):
    value = cfg[key]
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"{what or key} must be an integer >= 1, got {value!r}")
    return value


def _number(value, what, *, low=None, high=None, strict_low=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{what} must be a finite number, got {value!r}")
    if low is not None and (value < low or (strict_low and value == low)):
        raise ConfigError(f"{what} must be {'>' if strict_low else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ConfigError(f"{what} must be <= {high}, got {value!r}")


def validate_config(cfg: DictConfig | Mapping) -> DictConfig:
    """Checks names, sizes and coefficients of a composed config; returns it resolved.

    Raises :class:`ConfigError` naming the key and the valid choices.
    """
    cfg = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(dict(cfg))
    for group in ("variant", "form", "env", "ppo", "logger"):
        if group not in cfg:
            raise ConfigError(f"missing config group {group!r}")
    variant, form, env, ppo = cfg.variant, cfg.form, cfg.env, cfg.ppo
    _choice(variant.name, VARIANTS, "variant")
    _choice(variant.signal, (*SIGNALS, None), "variant.signal")
    _choice(variant.division, DIVISIONS, "variant.division")
    _number(variant.entropy_coeff, "variant.entropy_coeff", low=0)
    _number(variant.variance_coeff, "variant.variance_coeff", low=0)
    _choice(form.name, FORMS, "form")
    _choice(form.placement, PLACEMENTS, "form.placement")
    _choice(form.tv_trace_decay, ("none", "kappa_lmbda"), "form.tv_trace_decay")
    _choice(form.division_override, (*DIVISIONS, None), "form.division_override")
    _choice(form.count_target, COUNT_TARGETS, "form.count_target")
    _choice(form.network_loss_scale, NETWORK_LOSS_SCALES, "form.network_loss_scale")
    if not isinstance(form.truncation_as_termination, bool):
        raise ConfigError(
            f"form.truncation_as_termination must be true or false, got {form.truncation_as_termination!r}"
        )
    if form.placement == "reward" and variant.signal is not None and variant.division != "none":
        raise ConfigError(
            f"form.placement=reward adds c3 * sigma_hat to the reward before GAE: variant "
            f"{variant.name!r} divides by the advantage (division {variant.division!r}); use "
            "a variant without division or another placement"
        )

    _choice(env.name, TASKS, "env.name")
    _positive_int(env, "num_threads", "env.num_threads")
    _choice(cfg.logger.backend, LOGGERS, "logger.backend")
    _choice(ppo.policy, POLICIES, "ppo.policy")
    _positive_int(cfg, "cycles")
    num_envs = _positive_int(cfg, "num_envs")
    frames = _positive_int(ppo, "frames_per_cycle", "ppo.frames_per_cycle")
    if frames % num_envs:
        raise ConfigError(
            f"ppo.frames_per_cycle ({frames}) must be divisible by num_envs ({num_envs})"
        )
    if ppo.reset_per_cycle and frames // num_envs < EPISODE_STEPS:
        raise ConfigError(
            f"ppo.frames_per_cycle / num_envs = {frames // num_envs} steps per copy is shorter than an "
            f"episode ({EPISODE_STEPS}); with reset_per_cycle no episode would ever complete"
        )
    _positive_int(ppo, "epochs", "ppo.epochs")
    minibatch = _positive_int(ppo, "minibatch_size", "ppo.minibatch_size")
    if minibatch > frames:
        raise ConfigError(
            f"ppo.minibatch_size ({minibatch}) exceeds ppo.frames_per_cycle ({frames})"
        )
    _number(ppo.lr, "ppo.lr", low=0, strict_low=True)
    _number(ppo.adam_eps, "ppo.adam_eps", low=0, strict_low=True)
    for key in ("gamma", "lmbda", "kappa"):
        _number(ppo[key], f"ppo.{key}", low=0, high=1)
    _number(ppo.clip_epsilon, "ppo.clip_epsilon", low=0, strict_low=True)
    _number(ppo.critic_coeff, "ppo.critic_coeff", low=0)
    if ppo.clip_value is not None:
        _number(ppo.clip_value, "ppo.clip_value", low=0, strict_low=True)
    if ppo.max_grad_norm is not None:
        _number(ppo.max_grad_norm, "ppo.max_grad_norm", low=0, strict_low=True)
    if not ppo.num_cells or any(not isinstance(c, int) or c < 1 for c in ppo.num_cells):
        raise ConfigError(
            f"ppo.num_cells must be a non-empty list of positive integers, got {ppo.num_cells}"
        )
    _positive_int(cfg, "eval_every")
    _positive_int(cfg, "eval_episodes")
    _positive_int(cfg, "checkpoint_every")
    _positive_int(cfg, "torch_threads")
    if not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {cfg.seed!r}")
    return cfg
