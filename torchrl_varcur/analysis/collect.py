"""Collect a Hydra sweep into tidy tables: one row per run, and per-cycle learning curves.

Every job the sweep asked for appears, with a status: ``complete`` (a complete
``summary.json``), ``failed`` (``error.txt``), ``incomplete`` (started, neither), or
``missing`` (asked for in ``multirun.yaml``, never started). Nothing is dropped silently.
"""

from __future__ import annotations

import json
import math
import pathlib

import pandas as pd
from omegaconf import OmegaConf

from torchrl_varcur.trainers.metrics import read_metrics
from torchrl_varcur.trainers.run_dir import is_complete, read_error

RUN_COLUMNS = [
    "run_dir",
    "env",
    "variant",
    "form",
    "seed",
    "status",
    "best_reward",
    "best_iteration",
    "final_eval_success",
    "final_eval_return",
    "frames",
    "wall_time",
    "error",
]
METRICS = ("best_reward", "best_iteration", "final_eval_success")


def expected_jobs(sweep_dir) -> list[tuple[str, ...]] | None:
    """The jobs of ``multirun.yaml`` (Hydra's own sweep expansion), as sorted override tuples."""
    path = pathlib.Path(sweep_dir) / "multirun.yaml"
    if not path.is_file():
        return None
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    task = list(OmegaConf.load(path).hydra.overrides.task)
    overrides = OverridesParser.create().parse_overrides(task)
    batches = BasicSweeper.split_arguments(overrides, None)
    return [tuple(sorted(job)) for batch in batches for job in batch]


def _job_overrides(run_dir: pathlib.Path) -> tuple[str, ...] | None:
    path = run_dir / ".hydra" / "overrides.yaml"
    return tuple(sorted(OmegaConf.load(path))) if path.is_file() else None


def _override_value(job: tuple[str, ...], key: str):
    for item in job:
        k, _, v = item.partition("=")
        if k == key:
            return v
    return None


def collect_runs(sweep_dir) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(runs, curves)``: one row per job, and ``metrics.csv`` rows of the runs that have one."""
    sweep_dir = pathlib.Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"no sweep directory at {sweep_dir}")
    rows, curves, seen = [], [], set()
    for hydra_dir in sorted(sweep_dir.rglob(".hydra")):
        run_dir = hydra_dir.parent
        if not (hydra_dir / "config.yaml").is_file():
            continue
        cfg = OmegaConf.load(hydra_dir / "config.yaml")
        job = _job_overrides(run_dir)
        if job is not None:
            seen.add(job)
        row = {
            "run_dir": str(run_dir.relative_to(sweep_dir)),
            "env": cfg.env.name,
            "variant": cfg.variant.name,
            "form": cfg.form.name,
            "seed": cfg.seed,
        }
        error = read_error(run_dir)
        if is_complete(run_dir):
            summary = json.loads((run_dir / "summary.json").read_text())
            row.update(
                status="complete",
                **{k: summary.get(k, math.nan) for k in RUN_COLUMNS if k in summary},
            )
        elif error is not None:
            row.update(status="failed", error=error)
        else:
            row.update(status="incomplete")
        rows.append(row)
        if (run_dir / "metrics.csv").is_file():
            for m in read_metrics(run_dir / "metrics.csv"):
                curves.append(
                    {
                        "run_dir": row["run_dir"],
                        "env": row["env"],
                        "variant": row["variant"],
                        "seed": row["seed"],
                        "status": row["status"],
                        **m,
                    }
                )
    for job in expected_jobs(sweep_dir) or []:
        if job not in seen:
            rows.append(
                {
                    "run_dir": ",".join(job),
                    "env": _override_value(job, "env"),
                    "variant": _override_value(job, "variant"),
                    "seed": _override_value(job, "seed"),
                    "status": "missing",
                }
            )
    runs = pd.DataFrame(rows).reindex(columns=RUN_COLUMNS)
    return runs, pd.DataFrame(curves)
