"""`analyze --jobs` and `catalog index --jobs`: the same output, files, database and exit code whatever N.

The workers only read and compute; the analysis files and the catalog are written by the command's
own process in the files' order, so one bad file in the middle is reported the same way, at the same
place. No timing is asserted here: benchmarks/bench_parallel_analyze.py measures the speed-up.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import pytest
import sqlalchemy as sa

from coactbench.catalog import schema, store
from coactbench.cli import main
from coactbench.storage import analysis_path

# five runs, sorted by name as runs/ is: the third one's samples edited after it was closed
LAYOUT = (("a-step", "step"), ("b-wall", "wall"), ("c-edited", "step"), ("d-mls", "mls"), ("e-step", "step"))


def _edit_samples(path: Path) -> None:
    with h5py.File(path, "r+") as f:
        data = f["samples"]["command"][...]
        data[len(data) // 2] += 0.5
        f["samples"]["command"][...] = data


def _folder(root: Path, example_run) -> Path:
    runs = root / "runs"
    runs.mkdir(parents=True)
    for name, kind in LAYOUT:
        shutil.copy(example_run(kind), runs / f"{name}.h5")
    _edit_samples(runs / "c-edited.h5")
    return runs


def _analyses(runs: Path) -> dict[str, dict]:
    """Every analysis file, less the second it was written at."""
    out = {}
    for p in sorted(runs.glob("*.analysis.json")):
        if not p.is_file():
            continue
        doc = json.loads(p.read_text(encoding="utf-8"))
        assert doc.pop("created_utc")
        out[p.name] = doc
    return out


def _analyze(root: Path, args: list[str], capsys, monkeypatch) -> tuple[int, str, str]:
    monkeypatch.chdir(root)  # relative paths: the workers must read them from the same directory
    monkeypatch.delenv("COACTBENCH_DB", raising=False)
    code = main(["analyze", *args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def two_folders(tmp_path, example_run):
    return _folder(tmp_path / "one", example_run), _folder(tmp_path / "two", example_run)


def test_a_folder_analysed_on_two_processes_is_analysed_as_on_one(two_folders, capsys, monkeypatch):
    one, two = two_folders
    serial = _analyze(one.parent, ["--jobs", "1"], capsys, monkeypatch)
    parallel = _analyze(two.parent, ["--jobs", "2"], capsys, monkeypatch)
    assert serial[0] == parallel[0] == 2  # the edited run is reported, the others analysed
    assert parallel[1] == serial[1]  # the tables, in the files' order
    assert parallel[2] == serial[2]
    assert "not analysed: runs/c-edited.h5: its samples are not the ones recorded" in serial[2]
    assert _analyses(two) == _analyses(one)
    assert sorted(_analyses(one)) == [f"{n}.analysis.json" for n, _ in LAYOUT if n != "c-edited"]
    # the analysis files' bytes, but for the second each was written
    for p in sorted(one.glob("*.analysis.json")):
        first = p.read_text(encoding="utf-8").splitlines()
        second = (two / p.name).read_text(encoding="utf-8").splitlines()
        assert [x for x in first if "created_utc" not in x] == [x for x in second if "created_utc" not in x]


def test_json_output_is_the_same_on_two_processes(two_folders, capsys, monkeypatch):
    one, two = two_folders
    serial = _analyze(one.parent, ["--json", "-j", "1"], capsys, monkeypatch)
    parallel = _analyze(two.parent, ["--json", "-j", "2"], capsys, monkeypatch)
    assert serial[0] == parallel[0] == 2 and serial[2] == parallel[2]
    docs = [json.loads(out)["analyses"] for out in (serial[1], parallel[1])]
    for doc in docs:
        for d in doc:
            d.pop("created_utc")
    assert docs[0] == docs[1]
    assert [d["run_file"] for d in docs[0]] == [f"{n}.h5" for n, _ in LAYOUT if n != "c-edited"]


def test_named_files_stop_at_the_same_bad_file_on_two_processes(two_folders, capsys, monkeypatch):
    """Named files are all checked before anything is written: the edited one stops the command, whatever N."""
    one, two = two_folders
    names = [f"runs/{n}.h5" for n, _ in LAYOUT]
    serial = _analyze(one.parent, ["-j", "1", *names], capsys, monkeypatch)
    parallel = _analyze(two.parent, ["-j", "2", *names], capsys, monkeypatch)
    assert serial == parallel
    assert serial[0] == 2 and "error: runs/c-edited.h5: its samples are not the ones recorded" in serial[2]
    assert _analyses(one) == _analyses(two) == {}
    # analysed anyway: the same results, the same warning in the same place
    serial = _analyze(one.parent, ["-j", "1", "--allow-modified", *names], capsys, monkeypatch)
    parallel = _analyze(two.parent, ["-j", "2", "--allow-modified", *names], capsys, monkeypatch)
    assert serial == parallel and "its samples are not the ones recorded" in serial[2]
    assert len(_analyses(one)) == len(LAYOUT) and _analyses(one) == _analyses(two)


def test_the_first_write_that_fails_stops_a_parallel_analysis(two_folders, capsys, monkeypatch):
    """A write that fails (here: the third analysis file's place taken by a folder) stops the command there,
    on N processes as on one: the analyses before it written, none after it."""
    one, two = two_folders
    for runs in (one, two):
        shutil.copy(runs / "a-step.h5", runs / "c-edited.h5")  # a good run this time
        analysis_path(runs / "d-mls.h5").mkdir()  # its analysis cannot be renamed into place
    serial = _analyze(one.parent, ["-j", "1"], capsys, monkeypatch)
    parallel = _analyze(two.parent, ["-j", "2"], capsys, monkeypatch)
    assert serial == parallel
    assert serial[0] == 2 and "cannot write the analysis" in serial[2] and "d-mls.analysis.json" in serial[2]
    assert sorted(_analyses(one)) == ["a-step.analysis.json", "b-wall.analysis.json", "c-edited.analysis.json"]
    assert _analyses(one) == _analyses(two)
    assert not [p for p in two.iterdir() if p.name.endswith(".tmp")]


def _catalog(db: Path) -> dict[str, list]:
    """The catalog's tables, less the moment each row was written, the folder it was made in and the analysis
    files' hashes (each holds the second it was written)."""
    engine = sa.create_engine(f"sqlite:///{db}")
    out = {}
    with engine.connect() as conn:
        for table in (schema.entries, schema.results, schema.problems):
            rows = [dict(r) for r in conn.execute(sa.select(table)).mappings()]
            for row in rows:
                for col in ("indexed_utc", "seen_utc"):
                    row.pop(col, None)
                if "path" in row:
                    row["path"] = Path(row["path"]).name
                for col in ("file_mtime_ns", "analysis_mtime_ns", "analysis_sha256"):
                    if col in row:
                        row[col] = row[col] is not None
            out[table.name] = rows
    engine.dispose()
    return out


def _index(root: Path, jobs: str, capsys, monkeypatch) -> tuple[int, str, str]:
    monkeypatch.chdir(root)
    monkeypatch.delenv("COACTBENCH_DB", raising=False)
    code = main(["catalog", "index", "runs", "--db", "catalog.sqlite", "--jobs", jobs])
    out, err = capsys.readouterr()
    return code, out.split(" (")[0].replace(str(root), "ROOT"), err.replace(str(root), "ROOT")


def test_catalog_index_on_two_processes_writes_the_same_catalog(two_folders, capsys, monkeypatch):
    one, two = two_folders
    monkeypatch.setattr(store, "POOL_FROM_S", 0.0)  # a pool even for these few small files
    for runs in (one, two):
        assert _analyze(runs.parent, ["-j", "1"], capsys, monkeypatch)[0] == 2  # results to record
        (runs / "broken.h5").write_bytes(b"not an HDF5 file")  # unreadable, between b-wall and c-edited
    serial = _index(one.parent, "1", capsys, monkeypatch)
    parallel = _index(two.parent, "2", capsys, monkeypatch)
    assert serial == parallel
    assert serial[0] == 0 and "broken.h5: not indexed" in serial[2]
    assert serial[1].endswith("5 added, 0 updated, 0 unchanged, 1 unreadable")
    first, second = _catalog(one.parent / "catalog.sqlite"), _catalog(two.parent / "catalog.sqlite")
    assert first == second
    assert [e["path"] for e in first["entries"]] == [
        f"{n}.h5" for n in ("a-step", "b-wall", "c-edited", "d-mls", "e-step")
    ]
    assert first["results"] and [p["path"] for p in first["problems"]] == ["broken.h5"]
    # again: everything unchanged, on either
    assert _index(one.parent, "1", capsys, monkeypatch)[1] == _index(two.parent, "2", capsys, monkeypatch)[1]
