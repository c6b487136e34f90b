"""The catalog on SQLite and on a real PostgreSQL server: indexing (idempotent, incremental, tolerant), every
field recorded, finding by each filter, the schema version and its migrations, and the commands' hooks."""

from __future__ import annotations

import json

import pytest
import sqlalchemy as sa

from coactbench.catalog import Filters, find, index_paths, open_catalog, schema
from coactbench.cli import main
from coactbench.errors import InputError
from coactbench.storage import analysis_path

from .conftest import write_run


def _fleet(folder, n=200):
    """n small runs: two rigs, two operators, three kinds, over n days; a dc_gain on the mls ones."""
    folder.mkdir(exist_ok=True)
    paths = []
    for i in range(n):
        kind = ("mls", "step", "virtual_wall")[i % 3]
        results = {"dc_gain": (0.9 + i / 1000, "", [0.9 + i / 1000 - 0.002, 0.9 + i / 1000 + 0.002])}
        paths.append(
            write_run(
                folder / f"run{i:03d}.h5",
                kind=kind,
                rig_id=f"rig-{'ab'[i % 2]}",
                operator=("ana", "bo")[(i // 2) % 2],
                started_utc=f"2026-{1 + i // 28:02d}-{1 + i % 28:02d}T10:00:00.000000Z",
                results=results if kind == "mls" else None,
            )
        )
    return paths


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """_fleet's 200 runs, written once for the module's tests, which only read them (indexing reads a file; the
    catalog is each test's own): 200 run files cost some 7 s of CPU."""
    return _fleet(tmp_path_factory.mktemp("fleet") / "runs")


# the fleet's tests on one xdist worker, beside the PostgreSQL ones, so that it is written once (decision 0018)
on_the_fleets_worker = pytest.mark.xdist_group("postgresql")


@on_the_fleets_worker
def test_two_hundred_runs_index_once_then_are_skipped(catalog, fleet):
    folder = fleet[0].parent
    assert len(list(folder.glob("*.h5"))) == 200
    first = index_paths(catalog, [folder])
    assert (len(first.added), len(first.updated), first.skipped, first.problems) == (200, 0, 0, [])
    again = index_paths(catalog, [folder])
    assert (len(again.added), len(again.updated), again.skipped) == (0, 0, 200)
    with catalog.connect() as conn:
        assert conn.execute(sa.select(sa.func.count()).select_from(schema.entries)).scalar() == 200
        assert conn.execute(sa.select(sa.func.count()).select_from(schema.results)).scalar() == 67


def test_every_field_is_recorded(catalog, tmp_path):
    path = write_run(tmp_path / "a.h5", results={"dc_gain": (0.95, "", [0.94, 0.96]), "delay_s": (0.007, "s", None)})
    index_paths(catalog, [path])
    (row,) = find(catalog, Filters())
    assert row["entry_type"] == "run" and len(row["entry_id"]) == 36 and row["kind"] == "mls"
    assert (row["rig_id"], row["operator"], row["status"], row["analysis"]) == ("rig-a", "ana", "complete", "current")
    assert json.loads(row["instruments"]) == {"usm_board": "B-rig-a"}
    assert row["protocol_sha256"] == "0" * 64 and len(row["samples_sha256"]) == 64 and len(row["file_sha256"]) == 64
    assert row["started_utc"] == "2026-01-01T10:00:00.000000Z" and row["ended_utc"]
    (gain,) = find(catalog, Filters(result="dc_gain"))
    assert (gain["result_value"], gain["result_ci_low"], gain["result_ci_high"]) == (0.95, 0.94, 0.96)
    assert gain["result_u_expanded"] == pytest.approx(0.01)
    (delay,) = find(catalog, Filters(result="delay_s"))
    assert delay["result_unit"] == "s" and delay["result_u_expanded"] is None


def test_a_new_analysis_updates_the_entry(catalog, tmp_path):
    path = write_run(tmp_path / "a.h5")
    index_paths(catalog, [path])
    assert find(catalog, Filters())[0]["analysis"] == "none"
    write_run(tmp_path / "b.h5")  # another file beside it
    path.unlink()
    analysis_path(path).unlink(missing_ok=True)
    path = write_run(tmp_path / "a.h5", results={"dc_gain": (0.9, "", None)})
    report = index_paths(catalog, [tmp_path])
    assert len(report.updated) == 1 and len(report.added) == 1
    assert find(catalog, Filters(result="dc_gain"))[0]["result_value"] == 0.9


@on_the_fleets_worker
def test_find_filters_by_rig_kind_status_operator_dates_and_result_range(catalog, fleet, tmp_path):
    aborted = write_run(tmp_path / "aborted.h5", status="aborted", operator="cy", started_utc="2026-03-01T00:00:00Z")
    index_paths(catalog, [*fleet[:30], aborted])  # the fleet's first 30 runs: _fleet(folder, 30)
    assert {r["rig_id"] for r in find(catalog, Filters(rig="rig-b"))} == {"rig-b"}
    assert len(find(catalog, Filters(kind="step"))) == 10
    assert [r["operator"] for r in find(catalog, Filters(status="aborted"))] == ["cy"]
    assert len(find(catalog, Filters(operator="bo"))) == 14  # i = 2, 3, 6, 7, ... 26, 27
    # 2026-01-01 .. 2026-01-28 are the first 28 runs; --until a date includes that day
    assert len(find(catalog, Filters(since="2026-01-05", until="2026-01-10"))) == 6
    gains = find(catalog, Filters(result="dc_gain", result_min=0.905, result_max=0.92))
    assert [round(r["result_value"], 3) for r in gains] == [0.906, 0.909, 0.912, 0.915, 0.918]


def test_an_unreadable_file_is_listed_and_the_rest_indexed(catalog, db_url, tmp_path, capsys):
    _fleet(tmp_path / "runs", 3)
    (tmp_path / "runs" / "broken.h5").write_bytes(b"not an HDF5 file")
    assert main(["catalog", "index", str(tmp_path / "runs"), "--db", db_url]) == 0
    captured = capsys.readouterr()
    assert "3 added" in captured.out and "1 unreadable" in captured.out
    assert "broken.h5: not indexed: not a readable HDF5 file" in captured.err
    assert main(["catalog", "find", "--db", db_url, "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["entries"]) == 3


def test_find_refuses_bad_input_in_one_line(db_url, catalog, capsys):
    for args, message in (
        (["--since", "yesterday"], "--since: 'yesterday' is not a date"),
        (["--min", "1"], "--min/--max: give the result they bound with --result NAME"),
        (["--type", "folder"], "--type: 'folder' is not an entry type"),
    ):
        assert main(["catalog", "find", "--db", db_url, *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0]


def test_a_missing_sqlite_catalog_is_not_created_by_find(tmp_path, capsys):
    target = tmp_path / "none.sqlite"
    assert main(["catalog", "find", "--db", str(target)]) == 2
    assert "none.sqlite: no catalog there" in capsys.readouterr().err and not target.exists()


def test_an_older_catalog_is_migrated_and_a_newer_one_refused(db_url, monkeypatch, tmp_path):
    write_run(tmp_path / "a.h5")
    index_paths(open_catalog(db_url), [tmp_path / "a.h5"])
    # a release with schema 2 adds a column: its migration runs once, and the old entries read on
    added = []

    def to_v2(conn):
        conn.execute(sa.text("ALTER TABLE entries ADD COLUMN site VARCHAR(50)"))
        added.append(True)

    monkeypatch.setattr(schema, "SCHEMA_VERSION", 2)
    monkeypatch.setitem(schema.MIGRATIONS, 1, to_v2)
    engine = open_catalog(db_url)
    open_catalog(db_url)
    assert added == [True]
    with engine.connect() as conn:
        assert conn.execute(sa.text("SELECT value FROM catalog_meta WHERE key = 'schema_version'")).scalar() == "2"
        assert conn.execute(sa.text("SELECT count(*) FROM entries WHERE site IS NULL")).scalar() == 1
    monkeypatch.setattr(schema, "SCHEMA_VERSION", 1)
    with pytest.raises(InputError, match="catalog schema version 2 is newer than this coactbench reads"):
        open_catalog(db_url)


def test_run_and_analyze_index_what_they_write_when_a_catalog_exists(tmp_path, monkeypatch, capsys):
    from tests.conftest import PROTOCOLS

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("COACTBENCH_DB", raising=False)
    (tmp_path / "runs").mkdir()
    out = tmp_path / "runs" / "step.h5"
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--rig", "paper-usm-linear", "-o", str(out), "-q"]) == 0
    assert not (tmp_path / "runs" / "catalog.sqlite").exists()  # no catalog: nothing made
    assert main(["catalog", "index"]) == 0
    second = tmp_path / "runs" / "step2.h5"
    assert main(["run", str(PROTOCOLS / "step.yaml"), "--rig", "paper-usm-linear", "-o", str(second), "-q"]) == 0
    engine = open_catalog(None)
    assert {r["path"] for r in find(engine, Filters())} == {str(out), str(second)}
    assert find(engine, Filters(result="delay_s")) == []
    assert main(["analyze", str(second)]) == 0
    (delay,) = find(engine, Filters(result="delay_s"))
    assert delay["path"] == str(second) and delay["analysis"] == "current"
