"""What a run directory says about its run: complete, resumable, or failed (and why)."""

from __future__ import annotations

import json
import pathlib
import traceback

from torchrl_varcur.trainers.checkpoint import atomic_write_text

SUMMARY = "summary.json"
CHECKPOINT = "checkpoints/last.pt"
ERROR = "error.txt"


def is_complete(run_dir) -> bool:
    """Whether ``run_dir`` holds the ``summary.json`` of a finished run."""
    try:
        return bool(json.loads((pathlib.Path(run_dir) / SUMMARY).read_text()).get("complete"))
    except (OSError, ValueError):
        return False


def has_checkpoint(run_dir) -> bool:
    """Whether ``run_dir`` holds a checkpoint to resume from."""
    return (pathlib.Path(run_dir) / CHECKPOINT).is_file()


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
