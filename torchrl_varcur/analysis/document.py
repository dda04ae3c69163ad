"""A report as blocks (headings, paragraphs, lists, tables, folded tables, images), written
as ``report.md`` and ``report.html`` side by side.

Blocks are ``(kind, content)``: ``h1``/``h2``/``h3`` and ``p`` take text (Markdown's `code`
spans become ``<code>``), ``list`` a list of texts, ``table`` a DataFrame, ``details`` a
``(title, csv name, DataFrame)`` shown folded, ``img`` a file name beside the report.
"""

from __future__ import annotations

import html
import pathlib
import re

import pandas as pd

from torchrl_varcur.records.files import atomic_write_text


def write_report(blocks, out_dir, title: str) -> None:
    """``report.md`` and ``report.html`` of ``blocks`` in ``out_dir`` (each atomically)."""
    out_dir = pathlib.Path(out_dir)
    atomic_write_text(out_dir / "report.md", _markdown(blocks))
    atomic_write_text(out_dir / "report.html", _html(blocks, title))


def _fmt(v):
    if not isinstance(v, float):
        return v
    if v.is_integer() and abs(v) < 1e15:  # frames, counts: every digit (245760, not 2.458e+05)
        return f"{v:.0f}"
    return f"{v:.4g}"


def fmt_table(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` for display: floats to 4 significant digits, whole floats as integers."""
    return df.map(_fmt) if len(df) else df


def _markdown(blocks) -> str:
    out = []
    for kind, content in blocks:
        if kind in ("h1", "h2", "h3"):
            out.append(f"{'#' * int(kind[1])} {content}\n")
        elif kind == "p":
            out.append(f"{content}\n")
        elif kind == "list":
            out.append("\n".join(f"* {c}" for c in content) + "\n")
        elif kind == "table":
            out.append(_md_table(content) + "\n")
        elif kind == "details":
            title, csv, table = content
            out.append(
                f"<details><summary>{title} ({csv})</summary>\n\n{_md_table(table)}\n\n</details>\n"
            )
        elif kind == "img":
            out.append(f"![{content}]({content})\n")
    return "\n".join(out)


def _md_table(table: pd.DataFrame) -> str:
    return fmt_table(table).to_markdown(index=False) if len(table) else "(none)"


def _inline(text: str) -> str:
    """HTML-escaped text with Markdown's `code` spans as <code>."""
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", html.escape(text))


def _html_table(table: pd.DataFrame) -> str:
    return fmt_table(table).to_html(index=False, border=0) if len(table) else "<p>(none)</p>"


def _html(blocks, title: str) -> str:
    body = []
    for kind, content in blocks:
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{html.escape(content)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline(content)}</p>")
        elif kind == "list":
            body.append("<ul>" + "".join(f"<li>{_inline(c)}</li>" for c in content) + "</ul>")
        elif kind == "table":
            body.append(_html_table(content))
        elif kind == "details":
            title, csv, table = content
            body.append(
                f"<details><summary>{html.escape(title)} "
                f'(<a href="{html.escape(csv)}">{html.escape(csv)}</a>)</summary>'
                f"{_html_table(table)}</details>"
            )
        elif kind == "img":
            body.append(f'<img src="{html.escape(content)}" alt="{html.escape(content)}">')
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4;color:#222}"
        "table{border-collapse:collapse;font-size:13px;margin:0.5em 0}"
        "td,th{padding:3px 8px;border:1px solid #ccc;text-align:right}"
        "th{background:#f3f3f3} td:first-child,td:nth-child(2){text-align:left}"
        "img{max-width:100%;display:block;margin:0.5em 0}"
        "details{margin:0.4em 0} summary{cursor:pointer;font-weight:600}"
        "code{background:#f3f3f3;padding:0 3px}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n"
    )
