"""Analyse a sweep: ``python examples/analyze.py sweep_dir=multirun/<date>/<time> [out_dir=...]``.

Writes runs.csv, anova.csv, tukey.csv, table1.csv, welch.csv, games_howell.csv, iqm.csv,
improvement.csv, figures (PNG + SVG) and report.md / report.html (default
``<sweep_dir>/analysis``), and prints the report's reading. ``pseudo_replicated=true`` adds
the thesis' (wrong) statistics, every cycle of every run an observation, marked as such.
"""

from __future__ import annotations

import sys

from torchrl_varcur.analysis import analyze, plain_reading
from torchrl_varcur.analysis.cli import script_args


def main() -> None:
    args = script_args(__doc__, ("sweep_dir",), ("out_dir", "bootstrap_reps", "pseudo_replicated"))
    try:
        tables = analyze(
            args.sweep_dir,
            args.get("out_dir"),
            bootstrap_reps=int(args.get("bootstrap_reps", 2000)),
            pseudo_replicated=bool(args.get("pseudo_replicated", False)),
        )
    except FileNotFoundError as err:
        sys.exit(f"error: {err}")
    print(plain_reading(tables))
    print(tables["anova"].to_string(index=False))


if __name__ == "__main__":
    main()
