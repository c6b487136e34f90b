"""Catalog fixtures: the database under test (SQLite, and a real PostgreSQL server when .ci/run started one),
and small synthetic run files written with the project's RunWriter."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import sqlalchemy as sa

from coactbench.catalog import open_catalog
from coactbench.catalog.schema import metadata
from coactbench.storage import RunWriter, analysis_path, read_run

PG_ENV = "COACTBENCH_TEST_PG_URL"


def _reset_postgres(url: str) -> None:
    engine = sa.create_engine(url)
    with engine.begin() as conn:
        metadata.drop_all(conn)
        conn.execute(sa.text("DROP TABLE IF EXISTS catalog_meta_v0"))
    engine.dispose()


# one PostgreSQL test database for the whole suite: under pytest-xdist (.ci/run), every test that empties and
# fills it runs on the same worker (--dist loadgroup), one after the other (docs/decisions/0018)
@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.xdist_group("postgresql"))])
def db_url(request, tmp_path) -> str:
    """A fresh, empty catalog database: an SQLite file, or the PostgreSQL server's test database emptied."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'catalog.sqlite'}"
    url = os.environ.get(PG_ENV)
    if not url:
        pytest.skip(f"no PostgreSQL server: ${PG_ENV} is not set (.ci/run starts one and sets it)")
    _reset_postgres(url)
    return url


def write_run(
    path: Path,
    *,
    kind: str = "mls",
    rig_id: str = "rig-a",
    operator: str = "ana",
    started_utc: str = "2026-01-01T10:00:00.000000Z",
    status: str = "complete",
    results: dict[str, tuple[float, str, list[float] | None]] | None = None,
    rows: int = 50,
) -> Path:
    """A small run file (and, with `results`, a current analysis file beside it)."""
    writer = RunWriter(
        path,
        attrs={
            "kind": kind,
            "name": f"{kind}-test",
            "device": "sim",
            "operator": operator,
            "rig_id": rig_id,
            "seed": 1,
            "protocol_sha256": "0" * 64,
            "sample_hz": 1000.0,
            "command_hz": 100.0,
            "started_utc": started_utc,
        },
        protocol_yaml=f"kind: {kind}\n",
        rig_yaml=f"rig_id: {rig_id}\ninstruments:\n  usm_board: {{serial: B-{rig_id}}}\n",
    )
    for k in range(rows):
        writer.append(k / 1000, 0.1 * k, 0.09 * k, 0.0, (0.0, 0.0, 0.01 * k), 2, 0.0)
    writer.close(status)
    if results is not None:
        run = read_run(path, with_truth=False)
        doc = {
            "format": "coactbench.analysis",
            "format_version": 1,
            "run_id": run.attrs["run_id"],
            "samples_sha256": run.samples_sha256,
            "kind": kind,
            "results": {
                n: {"value": v, "unit": u, **({"ci95": ci} if ci else {})} for n, (v, u, ci) in results.items()
            },
            "verdicts": {},
            "warnings": [],
            "notes": [],
        }
        analysis_path(path).write_text(json.dumps(doc))
    return path


@pytest.fixture
def catalog(db_url):
    return open_catalog(db_url)
