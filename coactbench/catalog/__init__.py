"""A lab's memory: the catalog of run files and calibration folders, in SQLite or on a PostgreSQL server.

- `schema`: the tables (SQLAlchemy Core), the schema version and its migrations;
- `records`: what is recorded of a run file (ids, rig and instrument serials, hashes, status,
  dates, operator, its current analysis's results) and of a campaign folder (calibration.json);
- `store`: where the catalog is (`--db`, $COACTBENCH_DB, runs/catalog.sqlite), opening it,
  indexing (idempotent, incremental, tolerant), and `index_if_present` for run/analyze/calibrate;
- `query`: `find` by rig, kind, status, operator, dates and a result's range; a result's `series`.

Decision 0014 says why SQLAlchemy Core, which driver, and how indexing stays fast.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from ..errors import InputError
from .query import Filters, find, series
from .store import DEFAULT_PATH, ENV, IndexReport, catalog_url, describe, index_paths, open_catalog

__all__ = [
    "DEFAULT_PATH",
    "ENV",
    "Filters",
    "IndexReport",
    "catalog_url",
    "describe",
    "find",
    "index_if_present",
    "index_paths",
    "open_catalog",
    "series",
]


def present_catalog(paths: Iterable[Path]) -> str | None:
    """The catalog that files just written belong to: $COACTBENCH_DB, else a catalog.sqlite in runs/ or beside them."""
    if os.environ.get(ENV):
        return os.environ[ENV]
    places = [DEFAULT_PATH]
    for path in paths:
        path = Path(path)
        places += [path.parent / DEFAULT_PATH.name, path.parent.parent / DEFAULT_PATH.name]
    return next((str(p) for p in places if p.is_file()), None)


def index_if_present(paths: Iterable[Path]) -> list[str]:
    """Index what a command wrote, when a catalog exists; returns warnings (never raises for the catalog's sake).

    A command's work is done when this runs: a catalog that cannot be reached is a warning
    saying how to index later, not a failure of the command.
    """
    paths = [Path(p) for p in paths]
    db = present_catalog(paths)
    if db is None or not paths:
        return []
    try:
        report = index_paths(open_catalog(db), paths)
    except Exception as exc:  # the catalog is a convenience here; the command's own work is already done
        reason = str(exc) if isinstance(exc, InputError) else f"{exc.__class__.__name__}: {exc}"
        return [f"catalog {describe(catalog_url(db))} not updated ({reason}); run `coactbench catalog index` later"]
    return [f"catalog: {path}: {reason}" for path, reason in report.problems]
