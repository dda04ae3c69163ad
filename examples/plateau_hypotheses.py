"""The Push plateau's predictions over its analysis: ``python examples/plateau_hypotheses.py
analysis=<dir> [out=<csv>]``.

``<dir>`` is an ``examples/analyze.py sweep_dir=docs/results/push_study/push ...`` output (its
``plateau_games_howell.csv``, ``above_chance.csv`` and ``runs.csv``, whose complete Push runs
name the variants); the plan's rule
(``docs/results/push_study/PLAN.md``: P1 for ``tvad``, ``evad``, ``tdv``, ``tdvad``, P2 for
``rnd`` and ``original_entropy``, against ``original`` and ``noise``) through
:func:`~torchrl_varcur.analysis.plateau.plateau_hypotheses`. Prints the table and the
verdicts; ``out`` writes the table as CSV (atomically).
"""

from __future__ import annotations

import sys

from torchrl_varcur.analysis import plateau_hypotheses
from torchrl_varcur.analysis.cli import read_tables, script_args
from torchrl_varcur.records.files import atomic_write_text

TABLES = ("plateau_games_howell", "above_chance", "runs")


def main() -> None:
    args = script_args(__doc__, ("analysis",), ("out",))
    tables = read_tables([str(args.analysis)], TABLES, "an examples/analyze.py output of Push")
    runs = tables["runs"]
    runs = runs[(runs.status == "complete") & (runs.env == "PandaPushDense")]
    names = dict(zip(runs.variant, runs.variant_name, strict=True))
    try:
        out = plateau_hypotheses(tables["plateau_games_howell"], tables["above_chance"], names)
    except ValueError as err:
        sys.exit(f"error: {err}")
    if "out" in args:
        atomic_write_text(args.out, out.to_csv(index=False))
    print(out.to_string(index=False))
    helping = out[(out.prediction == "P1") & out.helps].variant.tolist()
    untested = out[out[["touch_vs_original_p", "above_p_holm"]].isna().any(axis=1)]
    print(
        "P1 (no reward-variance signal raises touches or runs above chance over original): "
        + (f"rejected by {', '.join(helping)}" if helping else "holds")
        + (
            f" (undefined tests, no effect detected: {', '.join(untested.variant)})"
            if len(untested)
            else ""
        )
    )
    p2 = out[(out.prediction == "P2") & out.helps & (out.beats_noise == True)]  # noqa: E712
    print(
        "P2 (rnd or more entropy does, and touches more than noise): "
        + (f"holds for {', '.join(p2.variant)}" if len(p2) else "holds for neither")
    )


if __name__ == "__main__":
    main()
