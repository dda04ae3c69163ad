"""A pre-registered study as data: the sweeps each stage runs, from its ``study.yaml``.

A study (spec section 13) is fixed before its first run: ``PLAN.md`` says why and
``study.yaml`` says what, and both are committed first. The file names

* ``code_commit``: the commit of the code that runs every stage; the stages run from a
  clean checkout whose code (``torchrl_varcur/``, ``examples/``, ``conf/``,
  ``pyproject.toml``) is that commit's (:func:`check_checkout`);
* ``budget``: the cycles of every run; ``common``: overrides every job gets;
* ``variants``: per variant its fixed overrides, the key its strength grid varies and the
  grid (none for ``original``), and whether it packs (``rnd`` does not);
* ``stages``: per stage its seeds (``first``, ``count`` and, for seeds disjoint across
  variants, ``stride``: variant ``i`` starts at ``first + i * stride``), its variants
  (``all``, or a list),
  whether they run at every grid value (screening) or at the selected one, and extra
  overrides (the sparse task's env), which replace the common ones of the same key, and
  where a stage's coefficients come from: its study's screening, or ``selection:``, the path
  (relative to the plan) of another study's ``selection.csv`` (part 2 of a question takes
  part 1's coefficients, never re-tuned).

:meth:`StudyPlan.sweeps` turns a stage into Hydra multirun commands, one sweep directory
per variant under ``<runs>/<stage>/``: a packed variant as one pack job of ``count`` seeds
per grid value (``seed=<first> seeds=<count>``, physics on 2 threads; with the plan's
``processes: P``, P > 1, the pack split over P processes of one physics thread each where
``count >= 2P``: the same numbers), an unpacked one as ``count`` single-run jobs two at a
time (joblib).
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
import subprocess

from omegaconf import OmegaConf

from torchrl_varcur.errors import PlanError

#: Names of run_study.py's own commands, which a plan's stage may not take.
RESERVED_STAGES = ("export", "report")

#: What must be the recorded commit's in the checkout a study runs from.
CODE_PATHS = ("torchrl_varcur", "examples", "conf", "pyproject.toml")


@dataclasses.dataclass(frozen=True)
class VariantPlan:
    """One variant of a study: its overrides, its strength grid (key and values), packed."""

    name: str
    overrides: tuple[str, ...]
    grid_key: str | None = None
    grid: tuple[float, ...] = ()
    packed: bool = True


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One Hydra multirun: its directory (relative to the runs root) and its overrides."""

    stage: str
    variant: str
    directory: str
    overrides: tuple[str, ...]

    def command(self, python: str, train: str, runs_root) -> list[str]:
        """The multirun's command line (``hydra.sweep.dir`` under ``runs_root``)."""
        sweep_dir = pathlib.Path(runs_root) / self.directory
        return [python, train, "-m", *self.overrides, f"hydra.sweep.dir={sweep_dir}"]


def _merge(overrides: list[str]) -> tuple[str, ...]:
    """Overrides with one value per key: a later one replaces an earlier one in its place
    (a stage's ``env=`` replaces the plan's common one; Hydra refuses a key twice)."""
    merged: dict[str, str] = {}
    for item in overrides:
        merged[item.partition("=")[0]] = item
    return tuple(merged.values())


def _fmt(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


@dataclasses.dataclass(frozen=True)
class StudyPlan:
    """A study's ``study.yaml`` (module docstring), checked as it is read."""

    name: str
    code_commit: str
    budget: int
    common: tuple[str, ...]
    variants: dict
    stages: dict
    directory: pathlib.Path | None = None  # the plan file's: a stage's selection is relative to it
    processes: int = 1  # a pack job's processes (processes=P), where it has >= 2P seeds

    @classmethod
    def load(cls, path) -> StudyPlan:
        """Read and check a ``study.yaml``; every refusal is a :class:`PlanError` naming it."""
        path = pathlib.Path(path)
        if not path.is_file():
            raise PlanError(f"no study plan at {path}")
        raw = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        missing = {"name", "code_commit", "budget", "variants", "stages"} - set(raw)
        if missing:
            raise PlanError(f"{path}: missing {sorted(missing)}")
        budget = raw["budget"]
        if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
            raise PlanError(f"{path}: budget must be a number of cycles >= 1, got {budget!r}")
        processes = raw.get("processes", 1)
        if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
            raise PlanError(f"{path}: processes must be an integer >= 1, got {processes!r}")
        variants = {}
        for name, v in raw["variants"].items():
            grid = tuple(float(x) for x in v.get("grid", ()))
            if bool(grid) != bool(v.get("grid_key")):
                raise PlanError(f"{path}: variant {name} needs both grid_key and grid, or neither")
            if any(x < 0 for x in grid):
                raise PlanError(f"{path}: variant {name}'s grid has a negative coefficient")
            variants[name] = VariantPlan(
                name,
                tuple(v.get("overrides", [f"variant={name}"])),
                v.get("grid_key"),
                grid,
                bool(v.get("packed", True)),
            )
        for stage, s in raw["stages"].items():
            if stage in RESERVED_STAGES:
                raise PlanError(f"{path}: {stage!r} is a command of run_study.py, not a stage name")
            if not re.fullmatch(r"[A-Za-z0-9_-]+", str(stage)):
                raise PlanError(f"{path}: stage name {stage!r} must be letters, digits, _ or -")
            if s.get("grid") != "all" and "selection" not in s and "screening" not in raw["stages"]:
                raise PlanError(
                    f"{path}: stage {stage} runs selected coefficients but the plan has no "
                    "screening stage and names no selection file"
                )
            seeds = s.get("seeds", {})
            if not {"first", "count"} <= set(seeds) or int(seeds["count"]) < 1:
                raise PlanError(f"{path}: stage {stage} needs seeds.first and seeds.count >= 1")
            stride = int(seeds.get("stride", 0))
            if stride and stride < int(seeds["count"]):
                raise PlanError(
                    f"{path}: stage {stage}'s seeds.stride ({stride}) is below seeds.count: "
                    "variants would share seeds"
                )
            selection = s.get("selection")
            if selection is not None and (not isinstance(selection, str) or s.get("grid") == "all"):
                raise PlanError(
                    f"{path}: stage {stage}'s selection must be a file's path, and a stage that "
                    "runs every grid value (grid: all) takes no selection"
                )
            listed = s.get("variants", "all")
            unknown = set() if listed == "all" else set(listed) - set(variants)
            if unknown:
                raise PlanError(f"{path}: stage {stage} names unknown variants {sorted(unknown)}")
        return cls(
            raw["name"],
            str(raw["code_commit"]),
            budget,
            tuple(raw.get("common", [])),
            variants,
            raw["stages"],
            path.resolve().parent,
            processes,
        )

    def selection_path(self, stage: str) -> pathlib.Path | None:
        """The selection file a stage takes its coefficients from (``selection:``, relative to
        the plan file: another study's ``selection.csv``), or None (its own screening's)."""
        selection = self.stages[stage].get("selection")
        if selection is None:
            return None
        return (self.directory or pathlib.Path()) / selection

    def stage_variants(self, stage: str) -> list[VariantPlan]:
        """The variants a stage runs, in the plan's order."""
        if stage not in self.stages:
            raise PlanError(f"unknown stage {stage!r}; the plan has {sorted(self.stages)}")
        listed = self.stages[stage].get("variants", "all")
        return [v for n, v in self.variants.items() if listed == "all" or n in listed]

    def sweeps(self, stage: str, selected: dict[str, float] | None = None) -> list[Sweep]:
        """The stage's Hydra multiruns. A stage with ``grid: all`` runs every grid value; any
        other needs ``selected`` (variant -> coefficient, from the screening)."""
        variants = self.stage_variants(stage)  # refuses an unknown stage
        spec = self.stages[stage]
        first, count = int(spec["seeds"]["first"]), int(spec["seeds"]["count"])
        # stride: variant i's seeds start at first + i * stride (disjoint across variants, as
        # the thesis' unseeded runs were); 0, the default: every variant on the same seeds.
        stride = int(spec["seeds"].get("stride", 0))
        out = []
        for i, v in enumerate(variants):
            start = first + i * stride
            overrides = [*self.common, f"cycles={self.budget}", *spec.get("overrides", [])]
            overrides += list(v.overrides)
            if v.grid_key is not None:
                if spec.get("grid") == "all":
                    values = v.grid
                elif selected is None or v.name not in selected:
                    raise PlanError(f"stage {stage} needs the selected coefficient of {v.name}")
                else:
                    values = (selected[v.name],)
                overrides.append(f"{v.grid_key}={','.join(_fmt(x) for x in values)}")
            if v.packed and count > 1:
                overrides += [f"seed={start}", f"seeds={count}"]
                if self.processes > 1 and count >= 2 * self.processes:
                    overrides += [f"processes={self.processes}", "env.num_threads=1"]
                else:
                    overrides.append("env.num_threads=2")
            else:
                overrides += [
                    f"seed=range({start},{start + count})",
                    "env.num_threads=1",
                    "hydra/launcher=joblib",
                    "hydra.launcher.n_jobs=2",
                ]
            out.append(Sweep(stage, v.name, f"{stage}/{v.name}", _merge(overrides)))
        return out


def check_checkout(repo, commit: str) -> None:
    """Refuse to run a study from ``repo`` unless its working tree is clean and its code
    (:data:`CODE_PATHS`) is ``commit``'s: editing the code while a study runs, or running it
    from another version, would change its jobs."""

    def git(*args):
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)

    if git("rev-parse", "--verify", f"{commit}^{{commit}}").returncode != 0:
        raise PlanError(f"{repo} does not hold the study's commit {commit}")
    status = git("status", "--porcelain").stdout.strip()
    if status:
        raise PlanError(
            f"{repo} has uncommitted changes; run the study from a clean checkout "
            f"(git worktree add <dir> <commit>):\n{status}"
        )
    changed = git("diff", "--name-only", commit, "HEAD", "--", *CODE_PATHS).stdout.split()
    if changed:
        raise PlanError(
            f"the code in {repo} is not the study's ({commit[:12]}): {', '.join(changed)} differ"
        )
