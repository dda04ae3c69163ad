"""The training app's command line before Hydra reads it: paths with ``=`` in them, and
output directories that cannot be written.

Hydra's override grammar splits ``key=value`` at the first ``=`` and refuses another one in
an unquoted value, so ``resume=multirun/x/seed=3,variant=tv`` (a sweep job's or a pack
seed's directory) fails with "mismatched input '='": :func:`quote_path_overrides` quotes the
value of the path keys. Hydra opens its log file in the run directory before the app runs,
so a read-only directory fails inside Hydra's logging set-up: :func:`unwritable_output`
says so first.
"""

from __future__ import annotations

import pathlib

from torchrl_varcur.errors import RunDirError
from torchrl_varcur.records.files import check_writable

#: The overrides whose values are paths.
PATH_KEYS = ("resume", "hydra.run.dir", "hydra.sweep.dir")


def _split(arg: str):
    key, sep, value = arg.partition("=")
    return (key, value) if sep and key.lstrip("+~") in PATH_KEYS else (None, None)


def quote_path_overrides(argv: list[str]) -> list[str]:
    """``argv`` with every unquoted path value holding ``=`` quoted for Hydra's parser
    (``resume=a/seed=3`` -> ``resume='a/seed=3'``); other arguments unchanged."""
    out = []
    for arg in argv:
        key, value = _split(arg)
        if key is not None and "=" in value and value[:1] not in ("'", '"'):
            quote = '"' if "'" in value else "'"
            arg = f"{key}={quote}{value}{quote}"
        out.append(arg)
    return out


def unwritable_output(argv: list[str]) -> str | None:
    """``cannot write <dir>: ...`` for the first output directory in ``argv``
    (``hydra.run.dir``, ``hydra.sweep.dir``, a ``resume=<run dir>`` path) that this process
    cannot write into or create (:func:`~torchrl_varcur.records.files.check_writable`),
    else None."""
    for arg in argv:
        key, value = _split(arg)
        if key is None or value.lower() in ("true", "false", ""):
            continue
        path = pathlib.Path(value.strip("'\""))
        try:
            check_writable(path / ".hydra" / "config.yaml")  # Hydra's first file there
        except RunDirError as err:
            return f"{err.strerror} (Hydra writes its log and .hydra/ there, the run its record)"
    return None
