"""Collect a Hydra sweep into tidy tables: one row per run, and per-cycle learning curves.

Every job the sweep asked for appears (a pack's job, ``seeds=K``, as its K runs), with a
status: ``complete`` (a complete ``summary.json``), ``duplicate`` (complete, but the same
number-changing config and seed as a run listed before it, e.g. from overlapping packs: not
a second observation), ``failed`` (``error.txt``), ``corrupt`` (an unreadable ``summary.json``),
``incomplete`` (started, none of these), or ``missing`` (asked for in ``multirun.yaml``,
never started). Nothing is dropped silently. A run is described by its own record
(``config.yaml`` with what it realised, and ``summary.json``); Hydra's ``.hydra/`` is read
only for a job that failed before writing one.

Runs are grouped by their realised configuration (:func:`label_groups`): two runs are one
group only if every number-changing key but the seed agrees. A key that splits a group is
named in its label, so the statistics never pool two configurations as one:

* the variant's and its form's keys (``variant.*``, ``form.*`` but the form's name) split
  the *variant* where its runs differ in them: ``evad[variant.variance_coeff=0.3]``;
* every other number-changing key (the form's name, ``ppo.*``, ``cycles``, ``num_envs``,
  ...) splits the *env* where any of its runs differ in it: ``PandaReachDense[ppo.lr=0.001]``
  is a setting of its own, analysed apart like another task, with its own ``original``.

``env_name`` keeps the unsplit env label, ``variant_name`` the variant's name in the table
(``tv`` for ``tv[variance_coeff=0.3]``), ``split_by`` the keys that split.
"""

from __future__ import annotations

import pathlib
import re

import pandas as pd
from omegaconf import OmegaConf

from torchrl_varcur.errors import SummaryError
from torchrl_varcur.records.labels import env_label
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.records.run_dir import (
    CONFIG,
    DERIVED_KEYS,
    PACK_SEED_DIR,
    number_changing_config,
    pack_checkpoints,
    pack_seed_dirs,
    read_error,
    read_record_config,
    read_summary,
    run_identity,
)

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
    "eval_episodes",
    "variance_coeff",
    "entropy_coeff",
    "frames",
    "wall_time",
    "error",
    "env_name",
    "variant_name",
    "split_by",
    "commit",
    "cpu",
    "warning",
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
    # (Hydra's own config.yaml files, in .hydra/ and its accepted/ copies, are not records.)
    records = {
        p.parent for p in sweep_dir.rglob(CONFIG) if ".hydra" not in p.relative_to(sweep_dir).parts
    }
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
            "variant_name": record["variant"]["name"],
            "form": realised["form"],
            "seed": record["seed"],
            "eval_episodes": record.get("eval_episodes"),
            "_config": number_changing_config(record),
        }
    cfg = OmegaConf.load(run_dir / ".hydra" / "config.yaml")  # failed before any record
    env = OmegaConf.to_container(cfg.env) if "env" in cfg else {}
    plain = {k: v for k, v in OmegaConf.to_container(cfg).items() if k not in DERIVED_KEYS}
    return {
        "env": env_label(OmegaConf.select(cfg, "env.name"), env),
        "variant": _variant_label(plain.get("variant") or {}),
        "variant_name": OmegaConf.select(cfg, "variant.name"),
        "form": OmegaConf.select(cfg, "form.name"),
        "seed": OmegaConf.select(cfg, "seed"),
        "seeds": OmegaConf.select(cfg, "seeds", default=1),
        "eval_episodes": OmegaConf.select(cfg, "eval_episodes", default=None),
        "_config": number_changing_config(plain),
    }


def _variant_label(variant: dict) -> str | None:
    """The label a run of this ``variant`` config is filed under, as its record would say
    (``evad[variance_coeff=0.3]``); its bare name where the config cannot be read as one."""
    from torchrl_varcur.objectives.variants import VARIANTS, Variant, label

    try:
        return label(Variant(**variant), VARIANTS)
    except (TypeError, ValueError):
        return variant.get("name")


#: The realised strengths a run's row carries: c3 (RND: ``c_int``) and c2.
STRENGTHS = ("variance_coeff", "entropy_coeff")

#: What a record made before runs recorded their provenance says of its code and machine.
UNRECORDED = "unrecorded"


def made_by(summary: dict) -> dict:
    """``commit`` and ``cpu`` of a run, from its summary's ``provenance`` (one per attempt;
    attempts that differ are joined with ``+``): the commit's first 12 digits with
    ``-dirty`` where its tree was not clean, and the CPU model with torch's SIMD level."""
    attempts = summary.get("provenance") or []
    if not attempts:
        return {"commit": UNRECORDED, "cpu": UNRECORDED}

    def commit(a):
        sha = str(a.get("commit", UNRECORDED))
        short = sha[:12] if len(sha) == 40 and all(c in "0123456789abcdef" for c in sha) else sha
        return short + ("-dirty" if a.get("dirty") else "")

    def cpu(a):
        return f"{a.get('cpu', UNRECORDED)} ({a.get('cpu_capability', '?')})"

    join = lambda values: "+".join(dict.fromkeys(values))  # noqa: E731 (order kept, once each)
    return {"commit": join(map(commit, attempts)), "cpu": join(map(cpu, attempts))}


def _per_seed(row: dict, seeds) -> list[dict]:
    """A job's row, once per seed of its pack (``seeds=K``: K runs, seed .. seed + K - 1)."""
    seeds = int(seeds or 1)
    if seeds == 1 or row.get("seed") is None:
        return [row]
    first = int(row["seed"])
    return [dict(row, seed=first + k) for k in range(seeds)]


def _unrecorded_seeds(sweep_dir: pathlib.Path, rows: list[dict]) -> list[dict]:
    """Failed rows for the seeds of a pack's job that wrote no record while others of its
    seeds did (a part of a pack split over processes that died before its first record):
    each seed's record names the job's seeds (``pack.seeds``), so none is silently dropped."""
    recorded = {r["run_dir"] for r in rows}
    out = []
    packed = [d for d in map(pathlib.Path, recorded) if re.fullmatch(r"seed=\d+", d.name)]
    for job_dir in sorted({d.parent for d in packed}):
        # The pack's own job directory (Hydra's record of the job, or a pack checkpoint),
        # not a directory where some seeds' runs were copied.
        is_job = (sweep_dir / job_dir / ".hydra" / "config.yaml").is_file()
        if not (is_job or pack_checkpoints(sweep_dir / job_dir)):
            continue
        seed_dirs = pack_seed_dirs(sweep_dir / job_dir)
        if not seed_dirs:
            continue
        try:
            record = read_record_config(seed_dirs[0])
        except Exception:  # listed as corrupt already
            continue
        seeds = ((record or {}).get("pack") or {}).get("seeds") or []
        described = _describe(seed_dirs[0], record)
        error = read_error(sweep_dir / job_dir) or "no record: its part of the pack never started"
        for seed in seeds:
            run_dir = str(job_dir / PACK_SEED_DIR.format(seed))
            if run_dir not in recorded:
                row = dict(described, seed=seed, run_dir=run_dir, status="failed", error=error)
                out.append(row)
    return out


def _sweeps(sweep_dir: pathlib.Path) -> list[pathlib.Path]:
    """The Hydra sweeps in ``sweep_dir``: itself, or each directory below it holding a
    ``multirun.yaml`` (a study's parts, merged); deepest first."""
    roots = {p.parent for p in sweep_dir.rglob("multirun.yaml")} | {sweep_dir}
    return sorted(roots, key=lambda p: len(p.parts), reverse=True)


def _sweep_of(run_dir: pathlib.Path, sweeps: list[pathlib.Path]) -> pathlib.Path:
    return next(s for s in sweeps if s == run_dir or s in run_dir.parents)


def collect_runs(sweep_dir) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(runs, curves)``: one row per job, and ``metrics.csv`` rows of the runs that have one.

    ``sweep_dir`` is a Hydra sweep, or a directory of several (each with its
    ``multirun.yaml``: a study's parts), which are merged; each sweep's missing jobs are
    its own."""
    sweep_dir = pathlib.Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"no sweep directory at {sweep_dir}")
    sweeps = _sweeps(sweep_dir)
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
            seen.add((_sweep_of(run_dir, sweeps), job))
        row = {"run_dir": str(run_dir.relative_to(sweep_dir)), **_describe(run_dir, record)}
        # A pack's job that failed before any of its seeds wrote a record: K failed runs.
        seeds = row.pop("seeds", 1)
        try:
            summary = read_summary(run_dir)
        except SummaryError as err:
            row.update(status="corrupt", error=str(err))
        else:
            # A run that stopped (a non-finite loss, ...) says why in error.txt and summary.json.
            error = read_error(run_dir) or (summary or {}).get("stopped")
            if summary is not None and summary.get("complete"):
                # The record's labels stand (the env's includes changed decoy keys).
                realised = summary.get("realised") or {}
                row.update(
                    {k: summary[k] for k in RUN_COLUMNS if k in summary and k not in row},
                    **{k: realised[k] for k in STRENGTHS if k in realised},
                    **made_by(summary),
                    warning="; ".join(summary.get("warnings") or []),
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
                curves.append({"run_dir": row["run_dir"], "seed": row["seed"], **m})
    rows.extend(_unrecorded_seeds(sweep_dir, rows))
    for sweep, job in ((s, j) for s in sweeps for j in expected_jobs(s) or []):
        if (sweep, job) not in seen:
            row = {
                "run_dir": str((sweep / ",".join(job)).relative_to(sweep_dir)),
                "env": _override_value(job, "env"),
                "variant": _override_value(job, "variant"),
                "seed": _override_value(job, "seed"),
                "status": "missing",
            }
            rows.extend(_per_seed(row, _override_value(job, "seeds")))
    label_groups(rows)
    runs = pd.DataFrame(rows).reindex(columns=RUN_COLUMNS)
    labels = runs.drop_duplicates("run_dir").set_index("run_dir")
    curves = pd.DataFrame(curves)
    if len(curves):
        at = labels.loc[curves.run_dir]
        curves.insert(1, "env", at.env.to_numpy())
        curves.insert(2, "variant", at.variant.to_numpy())
        curves.insert(4, "status", at.status.to_numpy())
    return runs, curves


#: Config keys that say what a variant computes: where one variant's runs differ in them,
#: they split its label. Every other number-changing key splits the env (a setting).
VARIANT_KEYS = ("variant.", "form.")
#: Labels themselves, or keys already in the label (the env's decoy keys: :func:`env_label`).
LABEL_KEYS = ("variant.name", "env.", "seed")


def _key_kind(key: str) -> str | None:
    if key == "form.name":
        return "setting"
    if any(key == k or (k.endswith(".") and key.startswith(k)) for k in LABEL_KEYS):
        return None
    return "variant" if key.startswith(VARIANT_KEYS) else "setting"


def _fmt_value(value) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)  # the shortest string that is this float: distinct values stay apart
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_fmt_value(v) for v in value) + "]"
    return str(value)


def _with_keys(label: str, items: list[str]) -> str:
    if not items:
        return label
    if label.endswith("]"):  # env_label's own keys: one bracket
        return f"{label[:-1]},{','.join(items)}]"
    return f"{label}[{','.join(items)}]"


#: The variant every other is compared with: a key that splits its runs splits the env.
REFERENCE = "original"
#: Keys a PPO preset sets: where the preset (``ppo.name``) differs, it names them all.
PRESET_KEYS = ("ppo.", "cycles", "num_envs")


def label_groups(rows: list[dict]) -> None:
    """Relabel ``rows`` (dicts with ``env``, ``variant`` and, where a config is known,
    ``_config``: its number-changing keys) by their realised configuration, in place.

    Within each env, the setting keys (:func:`_key_kind`) on which any two runs differ are
    appended to the env label, and so are the variant's keys on which :data:`REFERENCE`'s
    own runs differ (every setting keeps its own ``original`` to compare with); where the
    PPO preset differs, ``ppo.name`` stands for the keys it sets. Then, within each
    (setting, variant), the variant's keys on which its runs differ are appended to the
    variant label. ``env_name`` keeps the env label as it was, ``variant_name`` the variant's
    name, ``split_by`` the keys that split the row's group (a realised label's own keys,
    ``evad[variance_coeff=0.3]``, included).
    """
    for row in rows:
        row["env_name"] = row.get("env")
        row.setdefault("variant_name", row.get("variant"))
        label = str(row.get("variant") or "")
        own = label[label.index("[") + 1 : -1].split(",") if label.endswith("]") else []
        row["split_by"] = ",".join(item.partition("=")[0] for item in own)

    def differing(members, kind):
        configs = [r["_config"] for r in members if r.get("_config") is not None]
        keys = sorted({k for c in configs for k in c if _key_kind(k) == kind})
        absent = object()
        return [k for k in keys if len({repr(c.get(k, absent)) for c in configs}) > 1]

    def preset_named(members, keys):
        # Keys constant within each preset are the preset's: ppo.name says them all.
        if "ppo.name" not in keys:
            return keys
        configs = [r["_config"] for r in members if r.get("_config") is not None]
        presets: dict = {}
        for c in configs:
            presets.setdefault(c.get("ppo.name"), []).append(c)

        def per_preset(key):
            return all(len({repr(c.get(key)) for c in group}) == 1 for group in presets.values())

        return [
            k for k in keys if k == "ppo.name" or not (k.startswith(PRESET_KEYS) and per_preset(k))
        ]

    def apply(members, keys, column):
        for r in members:
            if keys and r.get("_config") is not None:
                items = [f"{k}={_fmt_value(r['_config'].get(k, '<absent>'))}" for k in keys]
                r[column] = _with_keys(r[column], items)
                r["split_by"] = ",".join(filter(None, [r["split_by"], *keys]))

    by_env: dict = {}
    for r in rows:
        by_env.setdefault(r.get("env"), []).append(r)
    for members in by_env.values():
        reference = [r for r in members if r.get("variant") == REFERENCE]
        keys = differing(members, "setting") + differing(reference, "variant")
        apply(members, preset_named(members, sorted(keys)), "env")
    by_variant: dict = {}
    for r in rows:
        by_variant.setdefault((r.get("env"), r.get("variant")), []).append(r)
    for members in by_variant.values():
        apply(members, differing(members, "variant"), "variant")
    for r in rows:
        r.pop("_config", None)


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
