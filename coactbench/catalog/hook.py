"""Whether a command's files belong to a catalog, and indexing them if so, without importing SQLAlchemy
unless there is a catalog: `run`, `analyze` and `calibrate` call this on every run (decision 0014)."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from ..errors import InputError

DEFAULT_PATH = Path("runs") / "catalog.sqlite"
ENV = "COACTBENCH_DB"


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
    from .store import catalog_url, describe, index_paths, open_catalog  # SQLAlchemy, only now

    try:
        report = index_paths(open_catalog(db), paths)
    except Exception as exc:  # the catalog is a convenience here; the command's own work is already done
        reason = str(exc) if isinstance(exc, InputError) else f"{exc.__class__.__name__}: {exc}"
        return [f"catalog {describe(catalog_url(db))} not updated ({reason}); run `coactbench catalog index` later"]
    return [f"catalog: {path}: {reason}" for path, reason in report.problems]
