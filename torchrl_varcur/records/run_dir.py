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
import re
import traceback

from omegaconf import OmegaConf

from torchrl_varcur.errors import CheckpointError, ConfigError, SummaryError
from torchrl_varcur.records.files import atomic_write_text, load_checkpoint

SUMMARY = "summary.json"
CONFIG = "config.yaml"
CHECKPOINT = "checkpoints/last.pt"
ERROR = "error.txt"
#: A pack's own checkpoint in its job directory; its seeds' runs are in ``seed=<s>/``.
PACK_CHECKPOINT = "checkpoints/pack.pt"
#: The checkpoint of one part of a pack split over processes (``processes=P``): seeds
#: ``first`` .. ``last`` of the job's, trained in one process.
PART_CHECKPOINT = "checkpoints/pack-{}-{}.pt"
PACK_SEED_DIR = "seed={}"

# What a run's config.yaml holds beside its config: what it computed (``realised``), its
# job's overrides and, for a seed of a pack, the pack's seeds and its index. Derived, written by the trainer, ignored when the file is read as a config.
DERIVED_KEYS = ("realised", "overrides", "pack")

# Keys that do not change a run's numbers: they may differ between a run and its resumption.
# (``cycles`` may grow while the run is unfinished; see check_run_dir.) Every other key must match.
NUMBER_NEUTRAL_KEYS = (
    "resume",
    "progress",
    "checkpoint_every",
    "env.num_threads",  # threaded stepping equals serial stepping bitwise (tested)
    "processes",  # a pack split over processes equals the pack in one bitwise (tested)
    "logger.",
    "cycles",
)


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


def pack_seed_dirs(job_dir) -> list[pathlib.Path]:
    """The seeds' run directories of a pack in ``job_dir`` that hold a record, by seed."""
    job_dir = pathlib.Path(job_dir)
    found = [
        d
        for d in job_dir.glob(PACK_SEED_DIR.format("*"))
        if re.fullmatch(r"seed=\d+", d.name) and has_record(d)  # not a sweep's seed=2,... job
    ]
    return sorted(found, key=lambda d: int(d.name.partition("=")[2]))


def pack_checkpoint(seeds, job_seeds) -> str:
    """The checkpoint, relative to the job directory, of the pack of ``seeds``: the job's
    :data:`PACK_CHECKPOINT` when they are all of ``job_seeds``, else the part's
    (:data:`PART_CHECKPOINT`, a pack split over processes)."""
    seeds, job_seeds = list(seeds), list(job_seeds)
    return PACK_CHECKPOINT if seeds == job_seeds else PART_CHECKPOINT.format(seeds[0], seeds[-1])


def pack_checkpoints(job_dir) -> list[str]:
    """The pack checkpoints ``job_dir`` holds (the whole pack's, its parts'), relative to it."""
    job_dir = pathlib.Path(job_dir)
    found = sorted(job_dir.glob(PART_CHECKPOINT.format("*", "*")))
    paths = [str(path.relative_to(job_dir)) for path in found]
    if (job_dir / PACK_CHECKPOINT).is_file():
        paths.insert(0, PACK_CHECKPOINT)
    return paths


def holds_pack(job_dir) -> bool:
    """Whether ``job_dir`` holds (part of) a pack of seeds: a pack checkpoint (the whole
    pack's or a part's) or a seed's record."""
    return bool(pack_checkpoints(job_dir)) or bool(pack_seed_dirs(job_dir))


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


# Keys added to the config after runs were recorded without them, with the value those runs
# had: a record lacking the key had that value (``seeds``: a single run).
ADDED_KEYS = {"seeds": 1}


def config_differences(old: dict, new: dict) -> list[str]:
    """``key: old -> new`` for every number-changing key on which two configs differ (a key
    of :data:`ADDED_KEYS` absent from either reads as its value there)."""
    a, b = _flatten(old), _flatten(new)
    for key, value in ADDED_KEYS.items():
        a.setdefault(key, value)
        b.setdefault(key, value)
    return [
        f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}"
        for key in sorted(set(a) | set(b))
        if not _neutral(key) and a.get(key, "<absent>") != b.get(key, "<absent>")
    ]


def number_changing_config(record: dict) -> dict:
    """A record's config as flat ``key: value`` pairs of the keys that change its numbers
    (``cycles`` included, ``seeds`` not: a seed packed or alone is the same run)."""
    config = {k: v for k, v in record.items() if k not in DERIVED_KEYS}
    return {
        k: v
        for k, v in _flatten(config).items()
        if (not _neutral(k) or k == "cycles") and k not in ADDED_KEYS
    }


def run_identity(record: dict) -> tuple:
    """What makes a run's numbers (:func:`number_changing_config`), as a sorted tuple."""
    return tuple(sorted((k, repr(v)) for k, v in number_changing_config(record).items()))


@dataclasses.dataclass
class RunDirState:
    """What an attempt found: ``fresh``, ``resume`` (with the checkpoint) or ``complete``."""

    status: str
    checkpoint: dict | None = None


def check_run_dir(run_dir, config: dict, resume: bool) -> RunDirState:
    """Decide what an attempt with ``config`` (plain values) may do in ``run_dir``.

    * a complete run (readable ``summary.json``) is ``complete`` for a resume with its
      config (a sweep's re-run skips it), refused for a fresh run or another config;
    * a checkpoint is resumed (``resume``) if the number-changing keys match;
    * a record with no checkpoint (a run that died before its first one) starts again
      (``fresh``) if its config matches;
    * ``resume`` with no record at all is refused (nothing to resume: a mistyped path).

    Refusals are ``ConfigError`` before any work: a differing config (every key named), a
    corrupt checkpoint or summary, ``cycles`` changed once the run reached either end.
    """
    run_dir = pathlib.Path(run_dir)
    ckpt = run_dir / CHECKPOINT
    if holds_pack(run_dir):
        seeds = [d.name for d in pack_seed_dirs(run_dir)]
        raise ConfigError(
            f"{run_dir} holds a pack of seeds ({', '.join(seeds) or PACK_CHECKPOINT}), not a "
            "single run: resume it with the pack's own seed and seeds=K, or choose another "
            "hydra.run.dir"
        )
    try:
        summary = read_summary(run_dir)
    except SummaryError as err:
        raise ConfigError(str(err)) from None
    try:
        record = read_record_config(run_dir)
    except Exception as err:  # YAML or OmegaConf errors: the record cannot be read
        raise ConfigError(f"corrupt: {run_dir / CONFIG} ({err})") from None
    complete = bool(summary and summary.get("complete"))
    if not resume and (complete or ckpt.is_file()):
        raise ConfigError(
            f"{run_dir} already holds a run ({', '.join(_record_files(run_dir))}): pass "
            "resume=true (with the run's own config) to continue it, or choose another "
            "hydra.run.dir"
        )
    state = None
    if ckpt.is_file():
        try:
            state = load_checkpoint(ckpt)
        except CheckpointError as err:
            raise ConfigError(str(err)) from None
        saved = state.get("config") or {}
    elif record is not None:
        saved = {k: v for k, v in record.items() if k not in DERIVED_KEYS}
    elif resume:
        raise ConfigError(
            f"resume=true, but {run_dir} holds no run ({CHECKPOINT}, {CONFIG}): nothing to "
            "resume; check the path, or drop resume to start a run there"
        )
    else:
        return RunDirState("fresh")
    differences = config_differences(saved, config)
    if differences:
        raise ConfigError(
            f"cannot use {run_dir}: it holds a run of another config ({'; '.join(differences)}). "
            "Resume with the run's own config, or start a new run elsewhere"
        )
    done = int(state["cycle"]) if state is not None else 0
    old, new = int(saved.get("cycles", config["cycles"])), int(config["cycles"])
    if new != old and done >= min(old, new):
        # A run that reached its last cycle has had its final evaluation; one cut short of
        # its new end would miss it: neither equals an uninterrupted run of `new` cycles.
        raise ConfigError(
            f"{run_dir} is a run of {old} cycles checkpointed at cycle {done}: cycles={new} "
            "cannot change it there; start a new run"
            if not complete
            else f"{run_dir} is a complete run of {old} cycles: it cannot be extended to "
            f"cycles={new} (its last evaluation and summary are final); start a new run"
        )
    if complete:
        return RunDirState("complete", state)
    return RunDirState("resume", state) if state is not None else RunDirState("fresh")


def _record_files(run_dir: pathlib.Path) -> list[str]:
    return [name for name in (CONFIG, SUMMARY, CHECKPOINT) if (run_dir / name).is_file()]


def discard_attempt(run_dir) -> None:
    """Remove what Hydra wrote for a refused attempt into a directory that held no run
    (``.hydra/``, ``train.log``). The directory itself stays: it may be the user's own
    (Hydra creates it before any check can run, so who made it cannot be told)."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.is_dir() or has_record(run_dir) or holds_pack(run_dir):
        return
    hydra_dir = run_dir / ".hydra"
    if hydra_dir.is_dir():
        for path in hydra_dir.iterdir():
            path.unlink()
        hydra_dir.rmdir()
    (run_dir / "train.log").unlink(missing_ok=True)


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


#: Hydra's files of a run, as the attempt that trained it last had them (``.hydra/accepted/``).
HYDRA_FILES = ("config.yaml", "overrides.yaml", "hydra.yaml")
ACCEPTED = ".hydra/accepted"


def remember_hydra_files(run_dir) -> None:
    """Keep a copy of ``.hydra/``'s files as this (accepted) attempt's Hydra wrote them, for
    :func:`restore_hydra_record` to put back after a later attempt is refused."""
    run_dir = pathlib.Path(run_dir)
    for name in HYDRA_FILES:
        src = run_dir / ".hydra" / name
        if src.is_file():
            atomic_write_text(run_dir / ACCEPTED / name, src.read_text())


def restore_hydra_record(run_dir) -> None:
    """Put ``.hydra/``'s files back as the run had them, after a refused (or skipped) attempt
    let Hydra write its own there: the copies the last accepted attempt kept
    (:func:`remember_hydra_files`), all of ``hydra.yaml`` included; for a run made before
    those copies, ``config.yaml``, ``overrides.yaml`` and ``hydra.yaml``'s task overrides
    from the run's own record (a pack's job directory from its first seed's, with the pack's
    first seed). An unreadable record leaves the files as they are (the refusal names it)."""
    run_dir = pathlib.Path(run_dir)
    if (run_dir / ACCEPTED).is_dir():
        for name in HYDRA_FILES:
            kept = run_dir / ACCEPTED / name
            if kept.is_file():
                atomic_write_text(run_dir / ".hydra" / name, kept.read_text())
        return
    try:
        record = read_record_config(run_dir)
        if record is None and holds_pack(run_dir):
            record = read_record_config(pack_seed_dirs(run_dir)[0])
            if record is not None and record.get("pack"):
                record["seed"] = record["pack"]["seeds"][0]
    except Exception:  # a corrupt record: the refusal already said so
        return
    if record is None:
        return
    overrides = record.get("overrides")
    record = {k: v for k, v in record.items() if k not in DERIVED_KEYS}
    hydra_dir = run_dir / ".hydra"
    atomic_write_text(hydra_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(record)))
    if overrides is None:
        return
    atomic_write_text(hydra_dir / "overrides.yaml", OmegaConf.to_yaml(OmegaConf.create(overrides)))
    hydra_yaml = hydra_dir / "hydra.yaml"
    try:
        hydra_cfg = OmegaConf.load(hydra_yaml)
        hydra_cfg.hydra.overrides.task = list(overrides)
    except Exception:  # absent or not Hydra's: nothing to restore there
        return
    atomic_write_text(hydra_yaml, OmegaConf.to_yaml(hydra_cfg))


__all__ = [
    "ACCEPTED",
    "CheckpointError",
    "ConfigError",
    "SummaryError",
    "ADDED_KEYS",
    "CHECKPOINT",
    "CONFIG",
    "DERIVED_KEYS",
    "ERROR",
    "HYDRA_FILES",
    "NUMBER_NEUTRAL_KEYS",
    "PART_CHECKPOINT",
    "PACK_CHECKPOINT",
    "PACK_SEED_DIR",
    "RunDirState",
    "SUMMARY",
    "check_run_dir",
    "clear_error",
    "config_differences",
    "discard_attempt",
    "has_checkpoint",
    "has_record",
    "holds_pack",
    "is_complete",
    "number_changing_config",
    "pack_checkpoint",
    "pack_checkpoints",
    "pack_seed_dirs",
    "read_error",
    "read_record_config",
    "read_summary",
    "remember_hydra_files",
    "restore_hydra_record",
    "run_identity",
    "write_error",
]
