"""A result over time from the catalog: its I-MR control chart, the rules that fire, and the chart as HTML.

`result_history` takes a result's series from the catalog (calibrations' means when any match,
else the runs' values), in start order, and charts it (`analysis.control_chart`: centre and
3-sigma limits from the first `baseline` points, Nelson's rules on every point). The acceptance
limits are the campaign's (or the protocol's) when the entries carry them. `history_html` draws
the individuals and moving-range charts (matplotlib, inline SVG) with each signal marked and
named, the limits, and the table of points, in one self-contained page.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from typing import Any

from sqlalchemy.engine import Engine

from .analysis.control_chart import RULES, ControlChart, control_chart
from .catalog import Filters, series
from .errors import InputError

DEFAULT_BASELINE = 10


@dataclass(frozen=True)
class History:
    result: str
    unit: str
    source: str  # calibration | run
    points: tuple[dict[str, Any], ...]  # catalog rows, oldest first
    chart: ControlChart
    limits: tuple[float | None, float | None]  # acceptance (min, max), when the entries carry one
    filters: Filters

    @property
    def drift(self) -> bool:
        return any(s.rule for s in self.chart.signals)

    def label(self, i: int) -> str:
        row = self.points[i]
        return f"{(row['started_utc'] or '')[:16]} {row['name']}"


def result_history(engine: Engine, result: str, f: Filters, baseline: int | None = None) -> History:
    """The chart of `result` over the entries matching `f`; too few points, or mixed units, is an InputError."""
    rows = series(engine, result, f)
    if len(rows) < 2:
        where = ", ".join(f"{k} {v}" for k, v in (("rig", f.rig), ("kind", f.kind)) if v)
        raise InputError(
            f"{result}: {len(rows)} value(s) in the catalog{' for ' + where if where else ''}; "
            f"a history needs at least 2 (index more with `coactbench catalog index`)"
        )
    units = {row["result_unit"] for row in rows}
    if len(units) > 1:
        raise InputError(f"{result}: the catalog holds it in several units ({', '.join(sorted(units))}); give --kind")
    b = min(baseline or DEFAULT_BASELINE, len(rows))
    if b < 2:
        raise InputError(f"--baseline: {baseline} points; the limits need at least 2")
    chart = control_chart([row["result_value"] for row in rows], b)
    lows = {row["result_limit_min"] for row in rows} - {None}
    highs = {row["result_limit_max"] for row in rows} - {None}
    limits = (min(lows) if lows else None, max(highs) if highs else None)
    return History(result, units.pop(), rows[0]["entry_type"], tuple(rows), chart, limits, f)


def signal_lines(h: History) -> list[str]:
    """One line per rule firing, on the point it fires on (numbered from 1)."""
    return [
        f"rule {s.rule} ({RULES[s.rule]}) fires on point {s.index + 1} ({h.label(s.index)})"
        for s in h.chart.signals
        if s.rule
    ]


def _figure(h: History) -> str:
    from .report.plotting import C_LIMIT, C_MODEL, C_OUT, new_figure, to_svg

    c = h.chart
    n = len(c.values)
    x = list(range(1, n + 1))
    fig = new_figure(5.2)
    ax, ax_mr = fig.subplots(2, 1, sharex=True, height_ratios=(2.2, 1.0))
    ax.plot(x, c.values, "o-", color=C_OUT, ms=3.5, label=h.result)
    ax.axhline(c.centre, color="k", lw=0.9, label=f"centre {c.centre:.6g}")
    for k, style in ((3, "--"), (2, ":"), (1, ":")):
        for sign in (1, -1):
            ax.axhline(c.centre + sign * k * c.sigma, color=C_MODEL, lw=0.8 if k == 3 else 0.5, ls=style)
    ax.axvspan(0.5, c.baseline + 0.5, color="#999999", alpha=0.12, label=f"baseline (points 1-{c.baseline})")
    for value, name in zip(h.limits, ("acceptance min", "acceptance max")):
        if value is not None:
            ax.axhline(value, color=C_LIMIT, lw=1.2, label=name)
    flagged = sorted({s.index for s in c.signals if s.rule})
    if flagged:
        ax.plot([i + 1 for i in flagged], [c.values[i] for i in flagged], "s", mfc="none", mec=C_LIMIT, ms=9)
        for i in flagged:
            ax.annotate(
                ",".join(map(str, h.chart.rules_at(i))),
                (i + 1, c.values[i]),
                xytext=(0, 7),
                textcoords="offset points",
                ha="center",
                fontsize=7,
                color=C_LIMIT,
            )
    ax.set_ylabel(f"{h.result} ({h.unit})" if h.unit else h.result)
    ax.set_title(f"Individuals: centre and ±1, 2, 3 sigma (sigma = {c.sigma:.3g}, moving range / 1.128)")
    ax.legend(loc="best", fontsize=7)
    ax_mr.plot(x[1:], c.moving_ranges, "o-", color=C_OUT, ms=3)
    ax_mr.axhline(c.mr_centre, color="k", lw=0.9)
    ax_mr.axhline(c.mr_ucl, color=C_MODEL, ls="--", lw=0.8)
    ax_mr.set_ylabel("moving range")
    ax_mr.set_xlabel("point (oldest first)")
    return to_svg(fig, "history")


PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{ title }}</title>
<style>body{font-family:sans-serif;margin:2em;max-width:60em}table{border-collapse:collapse}
td,th{border:1px solid #ccc;padding:2px 6px;font-size:0.9em}.flag{color:#c8302c;font-weight:bold}</style>
</head><body><h1>{{ title }}</h1>
<p>{{ summary }}</p>
{% if signals %}<ul class="flag">{% for s in signals %}<li>{{ s }}</li>{% endfor %}</ul>
{% else %}<p>No rule fires.</p>{% endif %}
<figure>{{ svg | safe }}</figure>
<table><tr>{% for c in columns %}<th>{{ c }}</th>{% endfor %}</tr>
{% for row in rows %}<tr>{% for c in row %}<td{% if loop.last and c %} class="flag"{% endif %}>{{ c }}</td>{% endfor %}</tr>{% endfor %}
</table></body></html>
"""


def table_rows(h: History) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    for i, row in enumerate(h.points):
        u = row["result_u_expanded"]
        rules = h.chart.rules_at(i)
        rows.append(
            (
                str(i + 1),
                (row["started_utc"] or "")[:19],
                row["name"] or "",
                f"{row['result_value']:.6g}",
                "" if u is None else f"{u:.2g}",
                row["result_verdict"] or "",
                ", ".join("MR" if r == 0 else str(r) for r in rules),
            )
        )
    return rows


COLUMNS = ("#", "started (UTC)", "name", "value", "U", "verdict", "rules")


def _number(value: Any) -> float | None:
    """A finite float, or None (JSON has no NaN or infinity: a value that could not be measured)."""
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def json_points(h: History) -> list[dict[str, Any]]:
    """The points as typed values: numbers as numbers (in the result's `unit`), times as ISO 8601 UTC, rules as ints."""
    c = h.chart
    points: list[dict[str, Any]] = []
    for i, row in enumerate(h.points):
        points.append(
            {
                "index": i + 1,
                "started_utc": row["started_utc"] or None,
                "name": row["name"] or "",
                "entry_type": row["entry_type"],
                "entry_id": row["entry_id"],
                "path": row["path"],
                "value": _number(row["result_value"]),
                "uncertainty": _number(row["result_u_expanded"]),
                "unit": h.unit,
                "moving_range": None if i == 0 else _number(c.moving_ranges[i - 1]),
                "verdict": row["result_verdict"] or None,
                "rules": list(c.rules_at(i)),
            }
        )
    return points


def history_json(h: History, chart: str) -> dict[str, Any]:
    """`history --json`: the chart's parameters, the points (`json_points`), the signals and the chart file."""
    c = h.chart
    return {
        "result": h.result,
        "unit": h.unit,
        "source": h.source,
        "baseline": c.baseline,
        "centre": _number(c.centre),
        "sigma": _number(c.sigma),
        "ucl": _number(c.ucl),
        "lcl": _number(c.lcl),
        "mr_centre": _number(c.mr_centre),
        "mr_ucl": _number(c.mr_ucl),
        "acceptance": {"min": _number(h.limits[0]), "max": _number(h.limits[1])},
        "points": json_points(h),
        "signals": [{"rule": s.rule, "point": s.index + 1} for s in c.signals],
        "chart": chart,
    }


def history_html(h: History) -> str:
    from jinja2 import Environment

    c = h.chart
    where = ", ".join(f"{k} {v}" for k, v in (("rig", h.filters.rig), ("kind", h.filters.kind)) if v)
    summary = (
        f"{len(h.points)} {h.source}s{' (' + where + ')' if where else ''}; baseline: points 1-{c.baseline}; "
        f"centre {c.centre:.6g} {h.unit}, sigma {c.sigma:.3g} {h.unit} (average moving range {c.mr_centre:.3g} / 1.128), "
        f"limits {c.lcl:.6g} .. {c.ucl:.6g}; moving-range limit {c.mr_ucl:.3g}"
    )
    page = Environment(autoescape=True).from_string(PAGE)
    return page.render(
        title=f"History of {html.escape(h.result)}",
        summary=summary,
        signals=signal_lines(h),
        svg=_figure(h),
        columns=COLUMNS,
        rows=table_rows(h),
    )
