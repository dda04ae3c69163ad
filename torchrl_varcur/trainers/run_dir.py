"""A run directory's own record, and what an attempt may do with it.

The record is what the run that made it wrote: ``config.yaml`` (the config, what it
realised, and the job's overrides), ``metrics.csv``, ``summary.json`` and
``checkpoints/last.pt``. It is written once by that run and never by an attempt that was
refused or failed before taking the directory: :func:`check_run_dir` decides, before any
env is built, whether an attempt starts a fresh run, resumes this one, or finds it complete;
and refuses (``ConfigError``, naming the keys) a resume whose config would change the
numbers. Hydra's ``.hydra/`` is only what Hydra last wrote there; the analysis reads the record.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import traceback

from omegaconf import OmegaConf

from torchrl_varcur.trainers.checkpoint import CheckpointError, atomic_write_text, load_checkpoint

SUMMARY = "summary.json"
CONFIG = "config.yaml"
CHECKPOINT = "checkpoints/last.pt"
ERROR = "error.txt"

# Keys that do not change a run's numbers: they may differ between a run and its resumption.
# (``cycles`` may grow while the run is unfinished; see check_run_dir.) Every other key must match.
NUMBER_NEUTRAL_KEYS = (
    "resume",
    "progress",
    "checkpoint_every",
    "env.num_threads",  # threaded stepping equals serial stepping bitwise (tested)
    "logger.",
    "cycles",
)


class SummaryError(ValueError):
    """A ``summary.json`` that cannot be read."""


def read_summary(run_dir) -> dict | None:
    """The run's ``summary.json`` (None if absent); :class:`SummaryError` if corrupt."""
    path = pathlib.Path(run_dir) / SUMMARY
    if not path.is_file():
        return None
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise SummaryError(f"corrupt: {path} ({err})") from None
    if not isinstance(summary, dict):
        raise SummaryError(f"corrupt: {path} (not a JSON object)")
    return summary


def is_complete(run_dir) -> bool:
    """Whether ``run_dir`` holds the (readable) ``summary.json`` of a finished run."""
    try:
        summary = read_summary(run_dir)
    except SummaryError:
        return False
    return bool(summary and summary.get("complete"))


def has_checkpoint(run_dir) -> bool:
    """Whether ``run_dir`` holds a checkpoint to resume from."""
    return (pathlib.Path(run_dir) / CHECKPOINT).is_file()


def has_record(run_dir) -> bool:
    """Whether ``run_dir`` holds a run's record (its config, summary or checkpoint)."""
    run_dir = pathlib.Path(run_dir)
    return any((run_dir / name).is_file() for name in (CONFIG, SUMMARY, CHECKPOINT))


def read_record_config(run_dir) -> dict | None:
    """The record's ``config.yaml`` as a plain dict (None without one)."""
    path = pathlib.Path(run_dir) / CONFIG
    if not path.is_file():
        return None
    return OmegaConf.to_container(OmegaConf.load(path))


def _flatten(tree, prefix="") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _neutral(key: str) -> bool:
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in NUMBER_NEUTRAL_KEYS)


def config_differences(old: dict, new: dict) -> list[str]:
    """``key: old -> new`` for every number-changing key on which two configs differ."""
    a, b = _flatten(old), _flatten(new)
    return [
        f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}"
        for key in sorted(set(a) | set(b))
        if not _neutral(key) and a.get(key, "<absent>") != b.get(key, "<absent>")
    ]


@dataclasses.dataclass
class RunDirState:
    """What an attempt found: ``fresh``, ``resume`` (with the checkpoint) or ``complete``."""

    status: str
    checkpoint: dict | None = None


def check_run_dir(run_dir, config: dict, resume: bool) -> RunDirState:
    """Decide what an attempt with ``config`` (plain values) may do in ``run_dir``.

    Raises ``ConfigError`` before any work: a fresh run into another run's record; a resume
    without a checkpoint; a corrupt checkpoint or summary; a resume whose number-changing
    keys differ from the checkpoint's config (all of them named); ``cycles`` below the
    checkpoint's cycle, or different from a complete run's.
    """
    from torchrl_varcur.trainers.config import ConfigError

    run_dir = pathlib.Path(run_dir)
    ckpt = run_dir / CHECKPOINT
    if not resume:
        if has_record(run_dir):
            raise ConfigError(
                f"{run_dir} already holds a run ({', '.join(_record_files(run_dir))}): pass "
                "resume=true to continue it, or choose another hydra.run.dir"
            )
        return RunDirState("fresh")
    if not ckpt.is_file():
        raise ConfigError(
            f"resume=true, but {run_dir} holds no checkpoint ({CHECKPOINT}): nothing to "
            "resume; check the path, or drop resume to start a run there"
        )
    try:
        state = load_checkpoint(ckpt)
        summary = read_summary(run_dir)
    except (CheckpointError, SummaryError) as err:
        raise ConfigError(str(err)) from None
    saved = state.get("config") or {}
    differences = config_differences(saved, config)
    if differences:
        raise ConfigError(
            f"cannot resume {run_dir}: its checkpoint was trained with another config "
            f"({'; '.join(differences)}). Resume with the run's own config, or start a new run"
        )
    done, cycles = int(state["cycle"]), int(config["cycles"])
    complete = bool(summary and summary.get("complete"))
    if complete:
        if cycles != int(saved.get("cycles", done)):
            raise ConfigError(
                f"{run_dir} is a complete run of {saved.get('cycles', done)} cycles: it cannot "
                f"be extended to cycles={cycles} (its last evaluation and summary are final); "
                "start a new run"
            )
        return RunDirState("complete", state)
    if cycles < done:
        raise ConfigError(
            f"{run_dir} is checkpointed at cycle {done}, past cycles={cycles}: it cannot be cut "
            "shorter"
        )
    return RunDirState("resume", state)


def _record_files(run_dir: pathlib.Path) -> list[str]:
    return [name for name in (CONFIG, SUMMARY, CHECKPOINT) if (run_dir / name).is_file()]


def write_error(run_dir, err: BaseException) -> None:
    """Record a failed run's exception and traceback in ``error.txt`` (atomically)."""
    text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    atomic_write_text(pathlib.Path(run_dir) / ERROR, text)


def clear_error(run_dir) -> None:
    """Forget a previous attempt's ``error.txt`` before trying again."""
    (pathlib.Path(run_dir) / ERROR).unlink(missing_ok=True)


def read_error(run_dir) -> str | None:
    """The last line of ``error.txt`` (the exception), or None."""
    path = pathlib.Path(run_dir) / ERROR
    if not path.is_file():
        return None
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    return lines[-1] if lines else "unknown error"


def restore_hydra_record(run_dir) -> None:
    """Rewrite ``.hydra/config.yaml`` and ``overrides.yaml`` from the run's own record, after a
    refused attempt let Hydra write its own there."""
    run_dir = pathlib.Path(run_dir)
    record = read_record_config(run_dir)
    if record is None:
        return
    overrides = record.pop("overrides", None)
    record.pop("realised", None)
    hydra_dir = run_dir / ".hydra"
    atomic_write_text(hydra_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(record)))
    if overrides is not None:
        atomic_write_text(
            hydra_dir / "overrides.yaml", OmegaConf.to_yaml(OmegaConf.create(overrides))
        )
