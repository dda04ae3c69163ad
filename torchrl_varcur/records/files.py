"""Atomic files: write to a temporary file in the same directory, then ``os.replace``.

A crash mid-write leaves the previous file intact, so the last good checkpoint survives,
and a scheduler's signal that arrives mid-write is handled once the file is complete.
Checkpoints are torch's files: torch is imported only to write or read one.
"""

from __future__ import annotations

import json
import os
import pathlib
import tempfile

from torchrl_varcur.errors import CheckpointError, RunDirError
from torchrl_varcur.records.signals import deferred_signals

# mkstemp creates files readable by their owner only; a run's files get the usual mode.
_UMASK = os.umask(0)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK


def _atomic_write(path: pathlib.Path, write) -> None:
    # The file, replaced (or cleaned up and its error named), before a scheduler's handler
    # runs: a handler's exit is not reported as a write error.
    with deferred_signals():
        _write_and_replace(pathlib.Path(path), write)


def _write_and_replace(path: pathlib.Path, write) -> None:
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        cause = _os_error(err)
        if cause is not None and not isinstance(err, RunDirError):
            raise RunDirError(
                cause.errno, f"cannot write {path}: {cause.strerror or cause}"
            ) from err
        raise


def check_writable(path) -> None:
    """Raise :class:`RunDirError` (``cannot write <path>: <reason>``) unless ``path`` can be
    written: its nearest existing ancestor is a writable directory and ``path`` itself is
    not a directory. For outputs named before long work (an evaluation's ``out=``)."""
    import errno

    path = pathlib.Path(path)
    if path.is_dir():
        raise RunDirError(errno.EISDIR, f"cannot write {path}: it is a directory")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise RunDirError(errno.ENOTDIR, f"cannot write {path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RunDirError(errno.EACCES, f"cannot write {path}: {parent} is not writable")


def _os_error(err: BaseException) -> OSError | None:
    """The OSError behind ``err`` (torch wraps them in RuntimeError), if any."""
    while err is not None:
        if isinstance(err, OSError):
            return err
        err = err.__cause__ or err.__context__
    return None


def atomic_torch_save(obj, path) -> None:
    """``torch.save`` that never leaves a half-written file at ``path``."""
    import torch

    _atomic_write(path, lambda f: torch.save(obj, f))


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    _atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    _atomic_write(path, lambda f: f.write(text.encode()))


def atomic_write_json(path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=float) + "\n")


def load_checkpoint(path) -> dict:
    """Load a checkpoint written by a trainer, a run's or a pack's (CPU tensors, full pickle:
    trusted files only).

    Raises :class:`CheckpointError` naming the file when it is missing, truncated or corrupt.
    """
    import torch

    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # EOFError, UnpicklingError, RuntimeError (zip), ...
        raise CheckpointError(
            f"corrupt or truncated checkpoint {path}: {type(err).__name__}: {err}"
        ) from None
    if not isinstance(state, dict) or not (
        {"cycle", "config"} <= state.keys() and state.keys() & {"loss", "members"}
    ):  # a run's checkpoint (its loss) or a pack's (its members)
        raise CheckpointError(f"{path} is not a torchrl_varcur checkpoint")
    return state


__all__ = [
    "CheckpointError",
    "RunDirError",
    "atomic_torch_save",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "check_writable",
    "load_checkpoint",
]
