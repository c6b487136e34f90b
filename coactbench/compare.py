"""Runs and calibrations side by side: each result's difference from the first, and whether it is significant.

Each argument is read as the catalog records it (`catalog.records`): a run's current analysis
(value with its 95 % interval, whose half-width is taken as its expanded uncertainty U), or a
calibration's mean with U. Results are matched by kind and name. The difference of entry b
from the reference a is significant when the normalised error E_n = |a − b| / sqrt(U_a² + U_b²)
exceeds 1 (ISO/IEC 17043, with U at about 95 %); without a U on both sides E_n is not stated.
`compare_html` overlays the runs of one kind (command and constraint against time) and draws
each calibration result's mean ± U, one figure per kind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .catalog.records import Record, ResultRow, record_of
from .errors import InputError


@dataclass(frozen=True)
class Cell:
    value: float | None
    u: float | None
    difference: float | None = None  # b - a (None for the reference)
    en: float | None = None

    @property
    def significant(self) -> bool:
        return self.en is not None and self.en > 1.0


@dataclass(frozen=True)
class Row:
    kind: str
    name: str
    unit: str
    cells: tuple[Cell | None, ...]  # one per entry; None where the entry has no such result


def normalised_error(a: float, u_a: float | None, b: float, u_b: float | None) -> float | None:
    """E_n = |a − b| / sqrt(U_a² + U_b²); None without both U, or when both are 0."""
    if u_a is None or u_b is None:
        return None
    denominator = math.hypot(u_a, u_b)
    return abs(a - b) / denominator if denominator > 0 else None


def load_entries(paths: list[Path]) -> list[Record]:
    """Each path's record; a run needs its current analysis (else an InputError saying to analyse it)."""
    if len(paths) < 2:
        raise InputError("compare needs at least two runs or calibrations")
    records = [record_of(p) for p in paths]
    for record in records:
        if record.entry_type == "run" and record.fields["analysis"] != "current":
            state = "is stale" if record.fields["analysis"] == "stale" else "is missing"
            raise InputError(f"{record.path}: its analysis {state}; run `coactbench analyze {record.path}` first")
    return records


def _key(r: ResultRow) -> tuple[str, str]:
    return r.kind, r.name


def compare_records(records: list[Record]) -> list[Row]:
    """The results the first entry shares with at least one other, with differences and E_n against the first."""
    tables = [{_key(r): r for r in rec.results if r.value is not None} for rec in records]
    rows = []
    for key, ref in tables[0].items():
        if not any(key in t for t in tables[1:]):
            continue
        cells: list[Cell | None] = [Cell(ref.value, ref.u_expanded)]
        for table in tables[1:]:
            other = table.get(key)
            if other is None or other.value is None or ref.value is None:
                cells.append(None)
                continue
            en = normalised_error(ref.value, ref.u_expanded, other.value, other.u_expanded)
            cells.append(Cell(other.value, other.u_expanded, other.value - ref.value, en))
        rows.append(Row(key[0], key[1], ref.unit, tuple(cells)))
    if not rows:
        raise InputError(f"{records[0].path}: shares no result with the others (compare entries of the same kind)")
    return rows


def _run_figures(records: list[Record]) -> list[tuple[str, str]]:
    """Per kind with two runs or more: their command and constraint overlaid against time, as SVG."""
    from .report.plotting import new_figure, thin, to_svg
    from .storage import read_run

    by_kind: dict[str, list[Record]] = {}
    for rec in records:
        if rec.entry_type == "run":
            by_kind.setdefault(str(rec.fields["kind"]), []).append(rec)
    out = []
    for kind, group in by_kind.items():
        fig = new_figure(3.4)
        ax = fig.subplots()
        for i, rec in enumerate(group):
            run = read_run(rec.path, with_truth=False)
            t, cmd, con = thin(run.samples["t"], run.samples["command"], run.samples["constraint"])
            line = ax.plot(t, con, lw=0.9, label=f"{i + 1}: {rec.path.name} constraint")[0]
            ax.plot(t, cmd, lw=0.6, ls=":", color=line.get_color())
        ax.set_xlabel("t (s)")
        ax.set_ylabel("angle (deg)")
        ax.set_title(f"{kind}: constraint (solid) and command (dotted), overlaid")
        ax.legend(loc="best", fontsize=7)
        out.append((f"{kind}: the runs overlaid", to_svg(fig, f"compare-{kind}")))
    return out


def _result_figure(rows: list[Row], records: list[Record]) -> tuple[str, str]:
    from .report.plotting import new_figure, to_svg

    fig = new_figure(max(2.0, 0.35 * len(rows) + 1.0))
    axes = fig.subplots(1, 1)
    for j, row in enumerate(rows):
        ref = row.cells[0]
        assert ref is not None and ref.value is not None
        scale = abs(ref.value) or 1.0
        for i, cell in enumerate(row.cells):
            if cell is None or cell.value is None:
                continue
            err = (cell.u or 0.0) / scale * 100
            axes.errorbar(
                (cell.value - ref.value) / scale * 100,
                j + 0.12 * i,
                xerr=err,
                fmt="o",
                ms=3,
                color=f"C{i}",
                label=records[i].path.name if j == 0 else None,
            )
    axes.set_yticks(range(len(rows)), [f"{r.kind} {r.name}" for r in rows])
    axes.set_xlabel("difference from the first, % of its value (bars: U)")
    axes.legend(loc="best", fontsize=7)
    return "every shared result against the first", to_svg(fig, "compare-results")


def compare_html(rows: list[Row], records: list[Record]) -> str:
    from jinja2 import Environment

    figures = [*_run_figures(records), _result_figure(rows, records)]
    page = Environment(autoescape=True).from_string(
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>compare</title></head>"
        "<body style='font-family:sans-serif;max-width:60em;margin:2em'><h1>Comparison</h1><ol>"
        "{% for r in records %}<li>{{ r.path }} ({{ r.entry_type }}, {{ r.fields.name }}, "
        "{{ r.fields.started_utc }})</li>{% endfor %}</ol>"
        "{% for caption, svg in figures %}<figure>{{ svg | safe }}<figcaption>{{ caption }}</figcaption>"
        "</figure>{% endfor %}</body></html>"
    )
    return page.render(records=records, figures=figures)
