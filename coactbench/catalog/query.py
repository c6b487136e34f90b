"""Finding entries in the catalog and a result's series over time (for `catalog find`, `history`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Engine

from . import schema

ENTRY_TYPES = ("run", "calibration")


@dataclass(frozen=True)
class Filters:
    """What `catalog find` and `history` filter on; None (or empty) filters nothing."""

    rig: str | None = None
    kind: str | None = None
    status: str | None = None
    operator: str | None = None
    since: str | None = None  # ISO date or time, UTC: started_utc >= since
    until: str | None = None  # started_utc < until (a date alone: up to the end of that day)
    entry_type: str | None = None
    result: str | None = None
    result_min: float | None = None
    result_max: float | None = None


def _until(value: str) -> str:
    """A bare date (YYYY-MM-DD) includes its whole day: everything before the next character after it."""
    return value + "T99" if len(value) == 10 else value


def _where(f: Filters) -> list[Any]:
    e = schema.entries.c
    # the results of the entry under test, as a table of their own: a query that already joins `results` (one
    # row per result) would otherwise correlate the subquery's every table away and leave it no FROM clause
    r = schema.results.alias("kind_results").c
    clauses: list[Any] = []
    if f.rig:
        clauses.append(e.rig_id == f.rig)
    if f.kind:
        in_calibration = sa.exists().where(r.entry == e.id, r.kind == f.kind).correlate(schema.entries)
        clauses.append(sa.or_(e.kind == f.kind, sa.and_(e.entry_type == "calibration", in_calibration)))
    if f.status:
        clauses.append(e.status == f.status)
    if f.operator:
        clauses.append(e.operator == f.operator)
    if f.since:
        clauses.append(e.started_utc >= f.since)
    if f.until:
        clauses.append(e.started_utc < _until(f.until))
    if f.entry_type:
        clauses.append(e.entry_type == f.entry_type)
    return clauses


def find(engine: Engine, f: Filters) -> list[dict[str, Any]]:
    """Entries matching the filters, oldest first; with `result`, one row per matching result (its value in range)."""
    e, r = schema.entries, schema.results
    if f.result:
        cols = [*e.c, *(c.label(f"result_{c.name}") for c in r.c if c.name not in ("id", "entry"))]
        query = sa.select(*cols).select_from(e.join(r, r.c.entry == e.c.id)).where(r.c.name == f.result)
        if f.kind:
            query = query.where(sa.or_(r.c.kind == f.kind, r.c.kind.is_(None)))
        if f.result_min is not None:
            query = query.where(r.c.value >= f.result_min)
        if f.result_max is not None:
            query = query.where(r.c.value <= f.result_max)
    else:
        query = sa.select(e)
    query = query.where(*_where(f)).order_by(e.c.started_utc, e.c.path)
    with engine.connect() as conn:
        return [dict(row) for row in conn.execute(query).mappings()]


def series(engine: Engine, result: str, f: Filters) -> list[dict[str, Any]]:
    """A result's values over time (one source: calibrations when any match, else runs), oldest first."""
    rows = find(engine, Filters(**{**vars(f), "result": result}))
    if f.entry_type is None:
        calibrations = [row for row in rows if row["entry_type"] == "calibration"]
        rows = calibrations or [row for row in rows if row["entry_type"] == "run"]
    return [row for row in rows if row["result_value"] is not None]


def problems(engine: Engine) -> list[dict[str, Any]]:
    with engine.connect() as conn:
        return [
            dict(row) for row in conn.execute(sa.select(schema.problems).order_by(schema.problems.c.path)).mappings()
        ]
