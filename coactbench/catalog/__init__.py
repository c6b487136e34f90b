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

import importlib
from typing import Any

# each name and the module that defines it: imported on first use, so that `run` pays for
# SQLAlchemy only when a catalog exists (hook.index_if_present)
_WHERE = {
    "DEFAULT_PATH": "hook",
    "ENV": "hook",
    "index_if_present": "hook",
    "present_catalog": "hook",
    "Filters": "query",
    "find": "query",
    "series": "query",
    "IndexReport": "store",
    "catalog_url": "store",
    "describe": "store",
    "index_paths": "store",
    "open_catalog": "store",
    "schema": None,
}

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
    "present_catalog",
    "schema",
    "series",
]


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    where = _WHERE[name]
    module = importlib.import_module(f"{__name__}.{where or name}")
    return module if where is None else getattr(module, name)
