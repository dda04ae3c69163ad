"""Per-cycle metrics of a run: ``metrics.csv``, the summary numbers (spec section 8), the curve."""

from __future__ import annotations

import csv
import io
import math

from torchrl_varcur.records.files import atomic_write_bytes, atomic_write_text

# Columns that measure the machine rather than the run: excluded from determinism checks.
TIMING_COLUMNS = ("wall_time", "fps")


class MetricsTable:
    """Rows of per-cycle metrics, written whole and atomically after every cycle.

    Rows are formatted once (again only when a new column appears), so writing the table
    after each of a run's cycles stays linear in its length, not quadratic.
    """

    def __init__(self, rows: list[dict] | None = None):
        self.rows: list[dict] = []
        self._columns: dict[str, None] = {}
        self._lines: list[str] = []
        for row in rows or []:
            self.append(row)

    def append(self, row: dict) -> None:
        row = dict(row)
        self.rows.append(row)
        if any(k not in self._columns for k in row):
            self._columns.update(dict.fromkeys(row))
            self._lines = [self._format(r) for r in self.rows]
        else:
            self._lines.append(self._format(row))

    def columns(self) -> list[str]:
        return list(self._columns)

    def _format(self, row: dict) -> str:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.columns(), restval="", lineterminator="\n")
        writer.writerow({k: _fmt(v) for k, v in row.items()})
        return buf.getvalue()

    def to_csv(self) -> str:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(self.columns())
        return buf.getvalue() + "".join(self._lines)

    def write(self, path) -> None:
        atomic_write_text(path, self.to_csv())

    def best(self) -> tuple[float, int]:
        """``best_reward`` (max cycle reward) and ``best_iteration`` (its 0-based cycle; ties: later)."""
        best_reward, best_iteration = -math.inf, -1
        for row in self.rows:
            r = row.get("cycle_reward", math.nan)
            if not math.isnan(r) and r >= best_reward:
                best_reward, best_iteration = r, row["cycle"]
        return best_reward, best_iteration

    def last_eval(self, keys=("eval_return", "eval_success")) -> dict[str, float]:
        """The most recent evaluation's ``keys`` (NaN if none ran)."""
        for row in reversed(self.rows):
            if not math.isnan(row.get("eval_return", math.nan)):
                return {k: row.get(k, math.nan) for k in keys}
        return dict.fromkeys(keys, math.nan)


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v


def read_metrics(path) -> list[dict]:
    """Rows of a ``metrics.csv``, numbers parsed (empty cells become NaN)."""
    with open(path, newline="") as f:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _parse(v: str):
    if v == "":
        return math.nan
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v


def plot_learning_curve(rows: list[dict], path, title: str) -> None:
    """PNG of cycle reward and evaluation success against frames (written atomically)."""
    # A Figure of its own, drawn by Agg: no pyplot (whose figure manager and backend are the
    # caller's, left as they were), nothing to close.
    from matplotlib.figure import Figure

    frames = [r["frames"] for r in rows]
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.plot(frames, [r["cycle_reward"] for r in rows], label="cycle reward")
    ax.set_xlabel("frames")
    ax.set_ylabel("mean episode return (raw)")
    evals = [
        (r["frames"], r["eval_success"])
        for r in rows
        if not math.isnan(r.get("eval_success", math.nan))
    ]
    handles, top = ax.get_lines(), ax
    if evals:
        top = ax.twinx()  # drawn over ax: the legend goes on it
        top.plot(*zip(*evals, strict=True), "o-", color="tab:green", label="eval success")
        top.set_ylim(-0.05, 1.05)
        top.set_ylabel("evaluation success rate")
        handles += top.get_lines()
    ax.set_title(title)
    top.legend(handles=handles, loc="lower right")
    # Fixed margins that hold both axes' labels at this size: tight_layout would measure
    # every text's extent first, a third of the figure's cost (written once per seed).
    fig.subplots_adjust(left=0.12, right=0.87, bottom=0.13, top=0.91)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    atomic_write_bytes(path, buf.getvalue())


__all__ = [
    "MetricsTable",
    "TIMING_COLUMNS",
    "plot_learning_curve",
    "read_metrics",
]
