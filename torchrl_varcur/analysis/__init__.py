"""Sweep analysis: tidy run tables, the thesis' ANOVA/Tukey with one observation per run,
robust aggregates, figures and a generated report."""

from torchrl_varcur.analysis.collect import collect_runs, expected_jobs
from torchrl_varcur.analysis.report import analyze, plain_reading, reading, summary_table
from torchrl_varcur.analysis.robust import (
    improvement_table,
    iqm,
    iqm_table,
    performance_profile,
    probability_of_improvement,
)
from torchrl_varcur.analysis.stats import (
    games_howell,
    levene,
    one_way_anova,
    table1,
    tukey_hsd,
    welch_anova,
)

__all__ = [
    "analyze",
    "collect_runs",
    "expected_jobs",
    "games_howell",
    "improvement_table",
    "iqm",
    "iqm_table",
    "performance_profile",
    "levene",
    "one_way_anova",
    "plain_reading",
    "probability_of_improvement",
    "reading",
    "summary_table",
    "table1",
    "tukey_hsd",
    "welch_anova",
]
