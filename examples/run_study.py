"""Run, export and report a pre-registered study, one stage per command.

    python examples/run_study.py plan=<study.yaml> stage=screening runs=<dir>     # train
    python examples/run_study.py plan=<study.yaml> stage=confirmation runs=<dir>  # selected coefficients
    python examples/run_study.py plan=<study.yaml> stage=sparse runs=<dir>
    python examples/run_study.py plan=<study.yaml> stage=export runs=<dir>        # records -> beside the plan
    python examples/run_study.py plan=<study.yaml> stage=export runs=<dir> only=reach,push  # or [reach,push]
    python examples/run_study.py plan=<study.yaml> stage=report                   # from the committed records

Every stage the plan names is a training stage (the decoy study's are ``screening``,
``confirmation`` and ``sparse``; the Table 1 study's ``reach``, ``push`` and their
controls). A training stage runs the plan's Hydra multiruns one after another (one sweep
directory per variant under ``<runs>/<stage>/``) from a clean checkout of the plan's code
(refused otherwise: ``git worktree add <dir> <plan commit>``); re-running it skips complete
jobs and resumes interrupted ones, and a failed sweep does not stop the others. A stage
without ``grid: all`` runs each variant at the coefficient its study's screening selected
(written to ``<runs>/selection.csv``), or, where it names one in ``selection:``, at another
study's: that study's exported ``selection.csv``, given as ``selection=<path>`` from
outside the clean checkout (checked: one env, a complete screening, one selected value in
each grid; copied to ``<runs>/selection.csv``). ``export`` copies every sweep's records
(no checkpoints) to the plan's directory, and ``<runs>/selection.csv`` where there is one
(``only=<stage>[,<stage>...]`` or ``only=[...]``: those stages' sweeps alone, e.g. the
finished one while another runs; each must have sweeps); ``report`` writes the study's
report there from those records (the decoy study's report: solved and trapped counts; a
plan of other stages is analysed with ``examples/analyze.py sweep_dir=<its records>``).
``dry_run=true`` prints the commands.
"""

from __future__ import annotations

import pathlib
import shlex
import subprocess
import sys

from omegaconf import ListConfig, OmegaConf

from torchrl_varcur.analysis.collect import collect_runs, export_records
from torchrl_varcur.analysis.study import select_coefficients
from torchrl_varcur.analysis.study_report import study_report
from torchrl_varcur.records.files import atomic_write_text
from torchrl_varcur.studies import PlanError, StudyPlan, check_checkout
from torchrl_varcur.studies.selection import checked_selection, read_selection

ROOT = pathlib.Path(__file__).resolve().parents[1]
OPTIONS = {"plan", "stage", "runs", "dry_run", "selection", "only"}


def selected_coefficients(plan: StudyPlan, stage: str, runs_root: pathlib.Path, write=True) -> dict:
    """This study's screening's selection (variant -> coefficient), written to
    ``<runs>/selection.csv``; refused if the screening is not complete (every grid value on
    the screening's seed count) or differs from the selection a stage already began with."""
    screening = runs_root / "screening"
    if not screening.is_dir():
        raise PlanError(f"no screening records in {screening}: run stage=screening first")
    runs, _ = collect_runs(screening)
    table = select_coefficients(runs)
    count = int(plan.stages["screening"]["seeds"]["count"])
    selected = checked_selection(table, plan, stage, str(screening), runs=count)
    _record(runs_root, table.to_csv(index=False), str(screening), write)
    return selected


def _record(runs_root: pathlib.Path, text: str, source: str, write: bool) -> None:
    # <runs>/selection.csv: what the study's selected stages run at; never silently changed
    record = runs_root / "selection.csv"
    if record.is_file() and record.read_text() != text:
        raise PlanError(f"{record} holds another selection than {source}: a stage began with it")
    if write:
        runs_root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(record, text)


def stage_selection(
    plan: StudyPlan, stage: str, runs_root: pathlib.Path, given=None, dry_run: bool = False
):
    """The coefficients a stage runs at: None for one that runs every grid value; for a stage
    that names another study's selection (``selection:``), the file given on the command line
    (``selection=<path>``: it lies outside this clean checkout), else the record of it a
    resumed stage left in ``<runs>/selection.csv``, else the plan's path; checked and recorded
    (a resumed stage must be given the same file); else this study's own screening's.
    ``selection=`` is refused for any other stage. A dry run writes nothing."""
    named = plan.selection_path(stage)
    if given is not None and named is None:
        raise PlanError(f"stage {stage} takes no selection= (its plan names none)")
    if plan.stages[stage].get("grid") == "all":
        return None
    if named is None:
        return selected_coefficients(plan, stage, runs_root, write=not dry_run)
    record = runs_root / "selection.csv"
    path = given or (record if record.is_file() else named)
    selected, text = read_selection(path, plan, stage)
    _record(runs_root, text, str(path), write=not dry_run)
    return selected


def train(plan: StudyPlan, stage: str, runs_root: pathlib.Path, dry_run: bool, given=None) -> int:
    """Run a stage's sweeps one after another (refused outside a clean checkout of the plan's
    code unless ``dry_run``); 1 if any sweep had a failed job, else 0."""
    if not dry_run:
        check_checkout(ROOT, plan.code_commit)
    selected = stage_selection(plan, stage, runs_root, given, dry_run)
    failed = []
    for sweep in plan.sweeps(stage, selected):
        cmd = sweep.command(sys.executable, str(ROOT / "examples" / "train.py"), runs_root)
        print("+", shlex.join(cmd), flush=True)
        if not dry_run and subprocess.run(cmd, cwd=ROOT).returncode != 0:
            failed.append(sweep.directory)  # its failed jobs wrote error.txt; go on
    if failed:
        print(f"sweeps with failed jobs: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


def export(plan: StudyPlan, runs_root: pathlib.Path, out: pathlib.Path, only=None) -> None:
    """Each sweep's records to ``out/<stage>/<variant>``, replacing an earlier export of it;
    ``only`` (stage names): those stages' sweeps alone (names checked before any copy)."""
    import shutil

    if isinstance(only, str):
        only = [only]
    stages = list(plan.stages) if only is None else list(dict.fromkeys(only))  # once each
    unknown = [s for s in stages if s not in plan.stages]
    if unknown or not stages:
        named = f"not {unknown}" if unknown else "none named"
        raise PlanError(f"only= must name stages of the plan ({named}): {', '.join(plan.stages)}")
    if only is not None:
        empty = [s for s in stages if not any(p.is_dir() for p in (runs_root / s).glob("*"))]
        if empty:
            raise PlanError(f"only= names stages with no sweeps in {runs_root}: {empty}")
    for stage in stages:
        for sweep in sorted(p for p in (runs_root / stage).glob("*") if p.is_dir()):
            dst = out / stage / sweep.name
            tmp = dst.with_name(dst.name + ".exporting")
            shutil.rmtree(tmp, ignore_errors=True)
            n = export_records(sweep, tmp)
            shutil.rmtree(dst, ignore_errors=True)
            tmp.rename(dst)
            print(f"exported {n} runs to {dst}")
    if (runs_root / "selection.csv").is_file():
        shutil.copy2(runs_root / "selection.csv", out / "selection.csv")


def main() -> int:
    """The command line: one stage (training, export or report) per call."""
    args = OmegaConf.from_cli()
    unknown = set(args) - OPTIONS
    if unknown or "plan" not in args or "stage" not in args:
        sys.exit(f"error: unknown option(s) {sorted(unknown)}\n\n{__doc__}" if unknown else __doc__)
    try:
        plan_path = pathlib.Path(args.plan).resolve()
        plan = StudyPlan.load(plan_path)
        stage = str(args.stage)
        if "only" in args and stage != "export":
            raise PlanError("only= is an option of stage=export")
        if stage in ("report",):
            study_report(plan_path.parent, plan_path.parent, plan.budget, title=plan.name)
            print(f"wrote {plan_path.parent / 'report.md'}")
            return 0
        if "runs" not in args:
            raise PlanError(f"stage={stage} needs runs=<directory of the study's sweeps>")
        runs_root = pathlib.Path(args.runs).resolve()
        if stage == "export":
            only = None
            if "only" in args:  # only=push, only=reach,push or only=[reach,push]
                given = args.only
                listed = given if isinstance(given, ListConfig) else str(given).split(",")
                only = [str(s).strip() for s in listed if str(s).strip()]
            export(plan, runs_root, plan_path.parent, only)
            return 0
        if stage not in plan.stages:
            raise PlanError(
                f"unknown stage {stage!r}: {', '.join([*plan.stages, 'export', 'report'])}"
            )
        given = pathlib.Path(args.selection).resolve() if "selection" in args else None
        return train(plan, stage, runs_root, bool(args.get("dry_run", False)), given)
    except (PlanError, FileNotFoundError, FileExistsError) as err:
        sys.exit(f"error: {err}")


if __name__ == "__main__":
    sys.exit(main())
