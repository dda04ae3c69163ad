"""A screening's selection as a study's stages read it: which coefficient each variant runs
at, checked before anything trains (spec section 13: chosen once on screening seeds, never
re-tuned, and a later stage or study must not start from a partial screening)."""

from __future__ import annotations

import math
import pathlib

import pandas as pd

from torchrl_varcur.errors import PlanError

COLUMNS = ("env", "variant_name", "coefficient", "runs", "solved", "selected")


def checked_selection(table: pd.DataFrame, plan, stage: str, where: str) -> dict[str, float]:
    """The coefficients (variant -> value) of a selection table (``select_coefficients``'s
    columns) for the variants ``stage`` of ``plan`` runs, refused (:class:`PlanError`, naming
    ``where``) unless it is one env's, every such variant was screened at every value of
    its grid on the same number of runs (a complete screening), and exactly one row of each
    is selected, at a value of its grid."""
    missing = set(COLUMNS) - set(table.columns)
    if missing:
        raise PlanError(f"{where}: not a selection table (no {sorted(missing)})")
    if table.env.nunique() != 1:
        raise PlanError(f"{where}: a selection of one env is needed, not {sorted(table.env)}")
    out = {}
    for v in plan.stage_variants(stage):
        if v.grid_key is None:
            continue
        rows = table[table.variant_name == v.name]
        screened = sorted(float(c) for c in rows.coefficient)
        counts = set(rows.runs.astype(int))
        if screened != sorted(v.grid) or len(counts) != 1:
            raise PlanError(
                f"{where}: {v.name} was not screened at every value of {list(v.grid)} on the "
                f"same number of runs (found {screened}, runs {sorted(counts)}): the screening "
                "is not complete"
            )
        picked = rows[rows.selected.astype(bool)]
        if len(picked) != 1 or math.isnan(float(picked.coefficient.iloc[0])):
            raise PlanError(f"{where}: {v.name} needs exactly one selected coefficient")
        out[v.name] = float(picked.coefficient.iloc[0])
    return out


def read_selection(path, plan, stage: str) -> tuple[dict[str, float], str]:
    """:func:`checked_selection` of the file at ``path``; also returns its text (for the
    stage's record)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise PlanError(
            f"stage {stage} takes its coefficients from {path}, which does not exist: that "
            "study's screening must be run and its selection.csv exported first"
        )
    text = path.read_text()
    return checked_selection(pd.read_csv(path), plan, stage, str(path)), text


__all__ = ["checked_selection", "read_selection"]
