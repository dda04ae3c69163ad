"""A screening's selection as a study's stages read it: which coefficient each variant runs
at, checked before anything trains (spec section 13: chosen once on screening seeds, never
re-tuned, and a later stage or study must not start from a partial screening)."""

from __future__ import annotations

import io
import math
import pathlib

import numpy as np
import pandas as pd

from torchrl_varcur.errors import PlanError

COLUMNS = ("env", "variant_name", "coefficient", "runs", "solved", "selected")


def checked_selection(
    table: pd.DataFrame, plan, stage: str, where: str, runs: int | None = None
) -> dict[str, float]:
    """The coefficients (variant -> value) of a selection table (``select_coefficients``'s
    columns) for the variants ``stage`` of ``plan`` runs, refused (:class:`PlanError`, naming
    ``where``) unless it is one env's, every variant was screened at every value of its grid
    on one number of runs for the whole table (``runs`` where given: a complete screening),
    and exactly one row of each is selected, at a value of its grid."""
    missing = set(COLUMNS) - set(table.columns)
    if missing:
        raise PlanError(f"{where}: not a selection table (no {sorted(missing)})")
    if table.env.isna().any() or table.env.nunique() != 1:
        raise PlanError(f"{where}: a selection of one env is needed, not {sorted(set(table.env))}")
    counts = set(pd.to_numeric(table.runs, errors="coerce"))
    if len(counts) != 1 or (runs is not None and counts != {runs}):
        expected = f" ({runs} each)" if runs is not None else ""
        raise PlanError(
            f"{where}: the screening is not complete: runs per value {sorted(counts)}{expected}"
        )
    selected = table.selected.map(_as_bool)
    if selected.isna().any():
        raise PlanError(f"{where}: 'selected' must be True or False in every row")
    out = {}
    for v in plan.stage_variants(stage):
        if v.grid_key is None:
            continue
        rows = table[table.variant_name == v.name]
        screened = sorted(float(c) for c in rows.coefficient)
        if screened != sorted(v.grid):
            raise PlanError(
                f"{where}: {v.name} was not screened at every value of {list(v.grid)} (found "
                f"{screened}): the screening is not complete"
            )
        picked = rows[selected[rows.index].astype(bool)]
        if len(picked) != 1 or math.isnan(float(picked.coefficient.iloc[0])):
            raise PlanError(f"{where}: {v.name} needs exactly one selected coefficient")
        out[v.name] = float(picked.coefficient.iloc[0])
    return out


def _as_bool(value):
    # a CSV's True/False (pandas' bool, or text): anything else is not an answer
    if isinstance(value, bool | np.bool_):
        return bool(value)
    return {"true": True, "false": False}.get(str(value).strip().lower())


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
    try:
        table = pd.read_csv(io.StringIO(text))
    except (ValueError, pd.errors.ParserError) as err:
        raise PlanError(f"{path}: not a readable selection table ({err})") from None
    return checked_selection(table, plan, stage, str(path)), text


__all__ = ["checked_selection", "read_selection"]
