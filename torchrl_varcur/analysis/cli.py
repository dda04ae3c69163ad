"""The analysis scripts' command lines (``key=value``, OmegaConf's): required and allowed
options, and the CSV tables a script reads from analysis outputs, checked before any work."""

from __future__ import annotations

import pathlib
import sys

import pandas as pd
from omegaconf import DictConfig, OmegaConf


def script_args(doc: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> DictConfig:
    """``sys.argv``'s options; exits with ``doc`` (the script's usage) where one of
    ``required`` is missing, and names any option outside ``required`` and ``optional``."""
    args = OmegaConf.from_cli()
    if not set(required) <= set(args):
        sys.exit(doc)
    unknown = set(args) - {*required, *optional}
    if unknown:
        sys.exit(f"error: unknown option(s) {sorted(unknown)}\n\n{doc}")
    return args


def read_tables(dirs: list[pathlib.Path], names: tuple[str, ...], hint: str) -> dict:
    """``{name: the concatenated <dir>/<name>.csv of every dir}``; exits naming every missing
    file (and ``hint``: what writes them) before reading any."""
    paths = {name: [pathlib.Path(d) / f"{name}.csv" for d in dirs] for name in names}
    missing = [str(p) for ps in paths.values() for p in ps if not p.is_file()]
    if missing:
        sys.exit(f"error: missing {', '.join(missing)} ({hint})")
    return {
        name: pd.concat([pd.read_csv(p) for p in ps], ignore_index=True)
        for name, ps in paths.items()
    }
