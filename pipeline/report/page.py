"""Pieces of the report's HTML pages (inline CSS, tables, figure sections, the page itself).

Used by the scene report (:mod:`pipeline.report.build`) and the study's own page
(:func:`pipeline.study.write_study_report`), so that both look alike and stay self-contained.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path

import xarray as xr

CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: 1em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; margin-top: 1.6em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; max-width: 60em; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0; }
td, th { border: 1px solid #ccc; padding: 2px 8px; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
pre { background: #f7f7f7; padding: 0.6em; font-size: 0.8em; overflow-x: auto; max-height: 30em; }
.note { color: #885; font-style: italic; }
"""


def fmt(v: float, digits: int = 3) -> str:
    return "–" if v is None or not math.isfinite(float(v)) else f"{float(v):.{digits}g}"


def table(header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 0) -> str:
    """An HTML table; the first ``left`` columns aligned left."""
    head = "".join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header))
    body = "".join(
        "<tr>"
        + "".join(f'<td class="{"l" if i < left else ""}">{html.escape(c)}</td>' for i, c in enumerate(r))
        + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def not_listed(total: int, limit: int, where: str) -> str:
    """The page's note on a table of the first ``limit`` of ``total`` rows ('' if all): ``where`` the rest are."""
    if total <= limit:
        return ""
    return (
        f'<p class="note">First {limit} of {total} rows listed; the other {total - limit} '
        f"are in {html.escape(where)}.</p>"
    )


def metrics_tables(ens: xr.Dataset, limit: int) -> str:
    """HTML tables: metric mean ± std per throw, and the first ``limit`` realizations' metrics at the last throw."""
    names = [
        m
        for m in (
            "fault_dip",
            "fault_dip_lower",
            "fault_dip_upper",
            "fault_zone_width",
            "fault_throw",
            "surface_throw",
            "broken_bonds",
            "broken_bond_fraction",
            "clamped_fraction",
        )
        if m in ens
    ]
    rows = []
    for t_i, t in enumerate(ens["throw"].values):
        row = [f"{t:g}"]
        for m in names:
            mean, std = ens[f"{m}_mean"].values[t_i], ens[f"{m}_std"].values[t_i]
            row.append(f"{fmt(mean)} ± {fmt(std, 2)}")
        rows.append(row)
    out = "<p>Ensemble mean ± standard deviation per throw.</p>" + table(["throw [m]", *names], rows)
    seeds = ens["seed"].values
    shown = min(limit, ens.sizes["realization"])
    rows = [
        [str(k), str(seeds[i]), *[fmt(ens[m].values[i, -1], 4) for m in names]]
        for i, k in enumerate(ens["realization"].values[:shown])
    ]
    rest = not_listed(ens.sizes["realization"], shown, "ensemble.nc (the metric variables by realization)")
    out += f"<p>Per realization at the largest throw ({float(ens['throw'][-1]):g} m).</p>" + table(
        ["realization", "seed", *names], rows
    )
    return out + rest


def section(stem: str, title: str, caption: str, path: Path | None, missing: str = "", note: str = "") -> str:
    """A figure's section: heading, the figure and its caption, or why it is not there."""
    out = f'<h2 id="{stem}">{html.escape(title)}</h2>'
    if note:
        caption = f"{caption} Shown: {note}."
    if path is not None:
        out += figure_html(path, title, caption)
    else:
        out += f'<p class="note">Not available: {html.escape(missing or "no data")}.</p>'
    return out


def figure_html(path: Path, title: str, caption: str = "") -> str:
    """One figure: the PNG beside the page, its caption."""
    cap = f"<figcaption>{html.escape(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="{html.escape(Path(path).name)}" alt="{html.escape(title)}">{cap}</figure>'


def page(title: str, parts: Sequence[str]) -> str:
    """A complete, self-contained HTML page (inline CSS, nothing fetched)."""
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title>"
        f"<style>{CSS}</style></head><body>\n" + "\n".join(parts) + "\n</body></html>\n"
    )
