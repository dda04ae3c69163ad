"""Collect a Hydra sweep into tidy tables: one row per run, and per-cycle learning curves.

Every job the sweep asked for appears (a pack's job, ``seeds=K``, as its K runs), with a
status: ``complete`` (a complete ``summary.json``), ``duplicate`` (complete, but the same
number-changing config and seed as a run listed before it, e.g. from overlapping packs: not
a second observation), ``failed`` (``error.txt``), ``corrupt`` (an unreadable ``summary.json``),
``incomplete`` (started, none of these), or ``missing`` (asked for in ``multirun.yaml``,
never started). Nothing is dropped silently. A run is described by its own record
(``config.yaml`` with what it realised, and ``summary.json``); Hydra's ``.hydra/`` is read
only for a job that failed before writing one.
"""

from __future__ import annotations

import pathlib

import pandas as pd
from omegaconf import OmegaConf

from torchrl_varcur.trainers.metrics import read_metrics
from torchrl_varcur.trainers.run_dir import (
    CONFIG,
    SummaryError,
    read_error,
    read_record_config,
    read_summary,
    run_identity,
)
from torchrl_varcur.trainers.schema import env_label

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
    "final_eval_trapped",
    "final_eval_touch_rate",
    "final_eval_cube_moved",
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
    return _expand(list(OmegaConf.load(path).hydra.overrides.task))


def _expand(overrides: list[str]) -> list[tuple[str, ...]]:
    """Hydra's own sweep expansion of override strings, each job as a sorted tuple (one
    spelling for every value: ``progress=false`` and the sweeper's ``progress=False`` agree)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(list(overrides))
    batches = BasicSweeper.split_arguments(parsed, None)
    return [tuple(sorted(job)) for batch in batches for job in batch]


def _job_overrides(run_dir: pathlib.Path, record: dict | None) -> tuple[str, ...] | None:
    if record is not None and record.get("overrides") is not None:
        overrides = list(record["overrides"])
    elif (run_dir / ".hydra" / "overrides.yaml").is_file():
        overrides = list(OmegaConf.load(run_dir / ".hydra" / "overrides.yaml"))
    else:
        return None
    jobs = _expand(overrides)
    return jobs[0] if len(jobs) == 1 else tuple(sorted(overrides))


def _override_value(job: tuple[str, ...], key: str):
    for item in job:
        k, _, v = item.partition("=")
        if k == key:
            return v
    return None


def _run_dirs(sweep_dir: pathlib.Path) -> list[pathlib.Path]:
    """Directories holding a run's record, or Hydra's files of a job that wrote none."""
    records = {p.parent for p in sweep_dir.rglob(CONFIG) if p.parent.name != ".hydra"}
    hydra_only = {p.parent for p in sweep_dir.rglob(".hydra") if (p / "config.yaml").is_file()}
    # A pack's job directory (seeds=K) holds Hydra's files and its seeds' runs below it: the
    # runs are the seeds'. A job that wrote no run at all is listed by its Hydra files.
    hydra_only = {d for d in hydra_only - records if not any(d in r.parents for r in records)}
    found = records | hydra_only
    return sorted(d for d in found if "analysis" not in d.relative_to(sweep_dir).parts)


def _describe(run_dir: pathlib.Path, record: dict | None) -> dict:
    if record is not None and "realised" in record:  # the run's own record
        realised = record["realised"]
        return {
            "env": env_label(record["env"]["name"], record["env"]),
            "variant": realised["variant"],
            "form": realised["form"],
            "seed": record["seed"],
        }
    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")  # failed before any record
    env = OmegaConf.to_container(cfg.env) if "env" in cfg else {}
    return {
        "env": env_label(OmegaConf.select(cfg, "env.name"), env),
        "variant": OmegaConf.select(cfg, "variant.name"),
        "form": OmegaConf.select(cfg, "form.name"),
        "seed": OmegaConf.select(cfg, "seed"),
        "seeds": OmegaConf.select(cfg, "seeds", default=1),
    }


def _per_seed(row: dict, seeds) -> list[dict]:
    """A job's row, once per seed of its pack (``seeds=K``: K runs, seed .. seed + K - 1)."""
    seeds = int(seeds or 1)
    if seeds == 1 or row.get("seed") is None:
        return [row]
    first = int(row["seed"])
    return [dict(row, seed=first + k) for k in range(seeds)]


def collect_runs(sweep_dir) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(runs, curves)``: one row per job, and ``metrics.csv`` rows of the runs that have one."""
    sweep_dir = pathlib.Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"no sweep directory at {sweep_dir}")
    rows, curves, seen, complete = [], [], set(), {}
    for run_dir in _run_dirs(sweep_dir):
        try:
            record = read_record_config(run_dir)
        except Exception as err:  # an unreadable config.yaml: listed, not a crash
            rows.append(
                {
                    "run_dir": str(run_dir.relative_to(sweep_dir)),
                    "status": "corrupt",
                    "error": f"corrupt: {run_dir / CONFIG} ({type(err).__name__})",
                }
            )
            continue
        job = _job_overrides(run_dir, record)
        if job is not None:
            seen.add(job)
        row = {"run_dir": str(run_dir.relative_to(sweep_dir)), **_describe(run_dir, record)}
        # A pack's job that failed before any of its seeds wrote a record: K failed runs.
        seeds = row.pop("seeds", 1)
        try:
            summary = read_summary(run_dir)
        except SummaryError as err:
            row.update(status="corrupt", error=str(err))
        else:
            error = read_error(run_dir)
            if summary is not None and summary.get("complete"):
                # The record's labels stand (the env's includes changed decoy keys).
                row.update(
                    {k: summary[k] for k in RUN_COLUMNS if k in summary and k not in row},
                    status="complete",
                )
                identity = run_identity(record)
                if identity in complete:  # e.g. overlapping packs: not a new observation
                    row.update(
                        status="duplicate",
                        error=f"the same config and seed as {complete[identity]}",
                    )
                else:
                    complete[identity] = row["run_dir"]
            elif error is not None:
                row.update(status="failed", error=error)
            else:
                row.update(status="incomplete")
        rows.extend(_per_seed(row, seeds))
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
            row = {
                "run_dir": ",".join(job),
                "env": _override_value(job, "env"),
                "variant": _override_value(job, "variant"),
                "seed": _override_value(job, "seed"),
                "status": "missing",
            }
            rows.extend(_per_seed(row, _override_value(job, "seeds")))
    runs = pd.DataFrame(rows).reindex(columns=RUN_COLUMNS)
    return runs, pd.DataFrame(curves)


#: What a committed study keeps of each run: its record, not its checkpoint or logs.
RECORD_FILES = ("config.yaml", "summary.json", "metrics.csv", "error.txt", ".hydra/overrides.yaml")


def export_records(sweep_dir, out_dir) -> int:
    """Copy a sweep's ``multirun.yaml`` and each run's record (:data:`RECORD_FILES`) to
    ``out_dir``, which must not exist yet; returns the number of runs. The copy analyses
    exactly like the sweep (``analyze(out_dir)``)."""
    import shutil

    sweep_dir, out_dir = pathlib.Path(sweep_dir), pathlib.Path(out_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"no sweep directory at {sweep_dir}")
    if out_dir.exists():
        raise FileExistsError(f"{out_dir} exists: export into a new directory")
    runs = _run_dirs(sweep_dir)
    out_dir.mkdir(parents=True)
    if (sweep_dir / "multirun.yaml").is_file():
        shutil.copy2(sweep_dir / "multirun.yaml", out_dir / "multirun.yaml")
    for run_dir in runs:
        for name in RECORD_FILES:
            src = run_dir / name
            if src.is_file():
                dst = out_dir / run_dir.relative_to(sweep_dir) / name
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
    return len(runs)
