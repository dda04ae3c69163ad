"""Table 1's hypotheses over its analyses: ``python examples/table1_hypotheses.py
analyses=<dir>,<dir> [out=<csv>]``.

Each ``<dir>`` is an ``examples/analyze.py ... pseudo_replicated=true`` output (its
``anova.csv`` and ``anova_pseudo.csv``), one per env (PandaPushDense and PandaReachDense);
the plan's rule (``docs/results/thesis_table1/PLAN.md``; per side, one observation per run
and the thesis' method, Holm at 0.05 over the four ANOVAs of both envs) through
:func:`~torchrl_varcur.analysis.thesis.table1_hypotheses`. Prints the table and the
verdicts; ``out`` writes the table as CSV (atomically).
"""

from __future__ import annotations

import pathlib
import sys

from torchrl_varcur.analysis import table1_hypotheses
from torchrl_varcur.analysis.cli import read_tables, script_args
from torchrl_varcur.records.files import atomic_write_text


def main() -> None:
    args = script_args(__doc__, ("analyses",), ("out",))
    items = [d.strip() for d in str(args.analyses).split(",")]
    if not all(items):
        sys.exit(f"error: an empty directory in analyses={args.analyses}")
    dirs = [pathlib.Path(d) for d in items]
    tables = read_tables(dirs, ("anova", "anova_pseudo"), "analyze.py ... pseudo_replicated=true")
    try:
        out = table1_hypotheses(tables["anova"], tables["anova_pseudo"])
    except ValueError as err:
        sys.exit(f"error: {err}")
    if "out" in args:
        atomic_write_text(args.out, out.to_csv(index=False))
    print(out.to_string(index=False))
    h1 = not out.per_run_rejects.any()
    print(f"H1 (one observation per run, no ANOVA rejects): {'holds' if h1 else 'rejected'}")
    artefacts = [f"{r.env} {r.metric}" for r in out[out.artefact].itertuples()]
    print(
        f"H2 (the thesis' method rejects where one observation per run does not): "
        f"{', '.join(artefacts) if artefacts else 'nowhere'}"
    )


if __name__ == "__main__":
    main()
