"""Sweep analysis: tidy run tables, the thesis' ANOVA/Tukey with one observation per run,
robust aggregates, figures and a generated report.

Reading a sweep needs neither torch nor MuJoCo: runs are read through
:mod:`torchrl_varcur.records`. The names below load their module on first use (PEP 562),
so ``import torchrl_varcur.analysis`` is quick and ``collect_runs`` needs only pandas.
"""

import importlib

_WHERE = {
    "analyze": "report",
    "plain_reading": "report",
    "reading": "report",
    "summary_table": "report",
    "collect_runs": "collect",
    "expected_jobs": "collect",
    "improvement_table": "robust",
    "iqm": "robust",
    "iqm_table": "robust",
    "performance_profile": "robust",
    "plateau_hypotheses": "plateau",
    "probability_of_improvement": "robust",
    "games_howell": "stats",
    "levene": "stats",
    "one_way_anova": "stats",
    "table1": "stats",
    "tukey_hsd": "stats",
    "welch_anova": "stats",
    "same_seed_control": "thesis",
    "table1_hypotheses": "thesis",
    "three_way_table1": "thesis",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_WHERE)
