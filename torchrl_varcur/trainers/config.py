"""Validation of the training config: every error is raised before any env is built.

The schema (:mod:`torchrl_varcur.trainers.schema`) owns the types and each group's own
meaning; this module converts a composed config into a :class:`TrainConfig`, refuses keys
the schema does not know, and checks the rules that span groups.
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_varcur.envs.suite import EPISODE_STEPS
from torchrl_varcur.errors import ConfigError
from torchrl_varcur.objectives.variants import Signal, realise
from torchrl_varcur.records.run_dir import DERIVED_KEYS
from torchrl_varcur.trainers.schema import TrainConfig


def _unknown_keys(node: DictConfig, schema: type, prefix: str = "") -> None:
    """Refuse keys the schema does not have (``+cylces=2`` would otherwise be dropped silently)."""
    hints = typing.get_type_hints(schema)
    known = [f.name for f in dataclasses.fields(schema)]
    for key in node.keys():
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f" (did you mean {prefix}{close[0]}?)" if close else ""
            where = prefix.rstrip(".") or "the config"
            raise ConfigError(
                f"unknown config key {prefix}{key}{hint}; {where} has {sorted(known)}"
            )
        child = hints.get(key)
        if dataclasses.is_dataclass(child) and not OmegaConf.is_missing(node, key):
            value = node[key]
            if isinstance(value, DictConfig):
                _unknown_keys(value, child, f"{prefix}{key}.")


def to_train_config(cfg: DictConfig | Mapping | TrainConfig) -> TrainConfig:
    """The typed :class:`TrainConfig` of a composed (or plain) config; :class:`ConfigError` else."""
    if isinstance(cfg, TrainConfig):
        return cfg
    node = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(dict(cfg))
    node = OmegaConf.masked_copy(node, [k for k in node.keys() if k not in DERIVED_KEYS])
    _unknown_keys(node, TrainConfig)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(TrainConfig), node)
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        first = str(err).splitlines()[0]
        key = getattr(err, "full_key", None)
        raise ConfigError(f"{key}: {first}" if key and key not in first else first) from None
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from None


def validate_config(cfg: DictConfig | Mapping | TrainConfig) -> TrainConfig:
    """Checks names, sizes and coefficients of a config; returns it typed.

    Raises :class:`ConfigError` naming the key and the valid choices.
    """
    cfg = to_train_config(cfg)
    ppo = cfg.ppo
    frames, num_envs = ppo.frames_per_cycle, cfg.num_envs
    if frames % num_envs:
        raise ConfigError(
            f"ppo.frames_per_cycle ({frames}) must be divisible by num_envs ({num_envs})"
        )
    if ppo.reset_per_cycle and frames // num_envs < EPISODE_STEPS:
        raise ConfigError(
            f"ppo.frames_per_cycle / num_envs = {frames // num_envs} steps per copy is shorter than an "
            f"episode ({EPISODE_STEPS}); with reset_per_cycle no episode would ever complete"
        )
    try:
        spec = realise(cfg.variant, cfg.form)
    except ValueError as err:
        raise ConfigError(
            f"variant {cfg.variant.name!r} in form {cfg.form.name!r}: {err}"
        ) from None
    if cfg.processes > 1 and cfg.seeds < 2 * cfg.processes:
        raise ConfigError(
            f"processes={cfg.processes} with seeds={cfg.seeds}: each process trains a part of "
            "the pack of at least 2 seeds (a pack of one seed rounds its batched update "
            "differently from a larger pack's), so processes <= seeds / 2"
        )
    if cfg.seeds > 1 and spec.signal == Signal.rnd:
        raise ConfigError(
            "variant 'rnd' cannot be packed (seeds > 1): TorchRL's RNDTransform holds one "
            "target and one predictor network and pools its statistics over the env's whole "
            "batch, and RNDLoss reduces to one mean over it, not one per seed; run seeds=1"
        )
    if cfg.seeds > 1 and spec.entropy_coeff > 0 and ppo.policy.value != "beta":
        raise ConfigError(
            f"an entropy bonus with ppo.policy={ppo.policy.value} cannot be packed (seeds > 1): "
            "its entropy has no closed form, and ClipPPOLoss's sampled estimate would draw "
            "from one stream for every seed inside the pack's update; use the beta policy"
        )
    if cfg.seeds > 1 and cfg.logger.backend.value == "wandb":
        raise ConfigError(
            "logger.backend=wandb cannot be packed (seeds > 1): W&B keeps one run per "
            "process; use csv or tensorboard (one log per seed), or seeds=1"
        )
    return cfg
