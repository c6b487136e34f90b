"""`history` from the catalog on SQLite and on PostgreSQL: filtered by --kind (with and without --type), over runs
and calibrations; its --json points as typed values (numbers, ISO times, rules as ints), the table as before, and
docs/json-outputs.md's history example holding the keys the command prints."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from coactbench.catalog import Filters, find, index_paths, series
from coactbench.cli import main

from .conftest import write_run

DOC = Path(__file__).resolve().parents[2] / "docs" / "json-outputs.md"
GAINS = (0.95, 0.951, 0.953, 0.952, 0.954)


def _runs(folder: Path) -> list[Path]:
    """Five mls runs with a dc_gain (95 % interval ± 0.01) and a delay_s, and three step runs with their own dc_gain."""
    folder.mkdir(exist_ok=True)
    paths = []
    for i, gain in enumerate(GAINS):
        results = {"dc_gain": (gain, "", [gain - 0.01, gain + 0.01]), "delay_s": (0.007 + i / 1e4, "s", None)}
        paths.append(write_run(folder / f"mls{i}.h5", started_utc=f"2026-01-0{i + 1}T10:00:00Z", results=results))
    for i in range(3):
        results = {"dc_gain": (0.5 + i / 100, "", None)}
        paths.append(
            write_run(folder / f"step{i}.h5", kind="step", started_utc=f"2026-02-0{i + 1}T10:00:00Z", results=results)
        )
    return paths


def _calibration(folder: Path, j: int, mean: float, kind: str = "mls") -> Path:
    """A campaign folder with a minimal calibration.json (what the catalog reads of one)."""
    folder.mkdir(parents=True)
    doc = {
        "format": "coactbench.calibration",
        "campaign": {"name": f"cal-{j}", "sha256": "1" * 64, "seed": j},
        "rig": {"rig_id": "rig-a", "instruments": {}},
        "runs": [{"run_id": f"run-{kind}-{j}", "status": "complete"}],
        "results": [
            {
                "name": "dc_gain",
                "unit": "",
                "mean": mean,
                "kind": kind,
                "protocol": f"{kind}.yaml",
                "U": 0.004,
                "k": 2.0,
                "limit": {"min": 0.93, "max": 0.99},
                "decision": "pass",
            }
        ],
        "device": "sim",
        "operator": "ana",
        "started_utc": f"2026-03-0{j + 1}T09:00:00Z",
        "ended_utc": f"2026-03-0{j + 1}T09:30:00Z",
        "decision": "pass",
    }
    (folder / "calibration.json").write_text(json.dumps(doc))
    return folder


def _history(db_url, tmp_path, capsys, *args) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(["history", *args, "--db", db_url, "-o", str(tmp_path / "h.html")])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_history_by_kind_with_and_without_type_run(catalog, db_url, tmp_path, capsys):
    index_paths(catalog, _runs(tmp_path / "runs"))
    for extra in ([], ["--type", "run"]):
        code, out, err = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "mls", *extra, "--json")
        assert code == 0, err
        doc = json.loads(out)
        assert doc["source"] == "run" and [p["value"] for p in doc["points"]] == list(GAINS)
        code, out, err = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "step", *extra, "--json")
        assert code == 0, err
        assert [p["value"] for p in json.loads(out)["points"]] == [0.5, 0.51, 0.52]
    # the human table on a filtered history, and a kind that has no such result
    code, out, err = _history(db_url, tmp_path, capsys, "delay_s", "--kind", "mls", "--type", "run")
    assert code == 0 and "delay_s (s), 5 runs" in out and "internal error" not in err
    code, _, err = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "virtual_wall")
    assert code == 2 and "0 value(s) in the catalog for kind virtual_wall" in err


def test_find_by_kind_and_result(catalog, db_url, tmp_path, capsys):
    """The same filter in `catalog find`: a kind and a result together (one row per result, joined)."""
    index_paths(catalog, _runs(tmp_path / "runs"))
    assert [r["result_value"] for r in find(catalog, Filters(kind="step", result="dc_gain"))] == [0.5, 0.51, 0.52]
    capsys.readouterr()
    assert main(["catalog", "find", "--kind", "mls", "--result", "dc_gain", "--db", db_url, "--json"]) == 0
    assert [e["result_value"] for e in json.loads(capsys.readouterr().out)["entries"]] == list(GAINS)


def test_history_by_kind_over_calibrations(catalog, db_url, tmp_path, capsys):
    index_paths(catalog, _runs(tmp_path / "runs"))
    for j, mean in enumerate((0.955, 0.957, 0.956)):
        _calibration(tmp_path / "cals" / f"c{j}", j, mean)
    _calibration(tmp_path / "cals" / "c9", 8, 0.4, kind="step")
    index_paths(catalog, [tmp_path / "cals"])
    assert [r["result_value"] for r in series(catalog, "dc_gain", Filters(kind="mls"))] == [0.955, 0.957, 0.956]
    code, out, err = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "mls", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["source"] == "calibration" and doc["acceptance"] == {"min": 0.93, "max": 0.99}
    assert [(p["value"], p["uncertainty"], p["verdict"]) for p in doc["points"]] == [
        (0.955, 0.004, "pass"),
        (0.957, 0.004, "pass"),
        (0.956, 0.004, "pass"),
    ]
    # the runs, asked for by type, next to the calibrations of the same kind
    code, out, err = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "mls", "--type", "run", "--json")
    assert code == 0 and json.loads(out)["source"] == "run" and len(json.loads(out)["points"]) == 5


def test_history_json_points_are_typed_and_the_table_is_text(catalog, db_url, tmp_path, capsys):
    index_paths(catalog, _runs(tmp_path / "runs"))
    code, out, err = _history(db_url, tmp_path, capsys, "delay_s", "--baseline", "3", "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["unit"] == "s"
    first, second = doc["points"][:2]
    assert first["index"] == 1 and second["index"] == 2
    assert first["started_utc"] == "2026-01-01T10:00:00Z"
    assert first["value"] == pytest.approx(0.007) and isinstance(first["value"], float)
    assert first["uncertainty"] is None and first["moving_range"] is None and first["unit"] == "s"
    assert second["moving_range"] == pytest.approx(1e-4)
    assert first["rules"] == [] and first["verdict"] is None and first["path"].endswith("mls0.h5")
    code, out, _ = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "mls", "--baseline", "3", "--json")
    points = json.loads(out)["points"]
    assert all(isinstance(p["value"], float) and isinstance(p["index"], int) for p in points)
    assert [p["uncertainty"] for p in points] == pytest.approx([0.01] * 5)
    assert all(isinstance(r, int) for p in points for r in p["rules"])
    # the table keeps the display text
    code, out, _ = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "mls", "--baseline", "3")
    assert code == 0 and "started (UTC)" in out and "2026-01-01T10:00:00" in out and "0.953" in out
    assert re.search(r"│ 1 │ 2026-01-01T10:00:00 │ mls-test │\s+0\.95 │ 0\.01 │", out)


def _doc_history_example() -> dict:
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("`coactbench history RESULT --json`") :]
    block = section[section.index("```json") + len("```json") : section.index("```\n", section.index("```json") + 7)]
    return json.loads(block)


def test_the_docs_history_example_has_the_keys_the_command_prints(catalog, db_url, tmp_path, capsys):
    index_paths(catalog, _runs(tmp_path / "runs"))
    code, out, _ = _history(db_url, tmp_path, capsys, "dc_gain", "--kind", "mls", "--json")
    assert code == 0
    doc = json.loads(out)
    example = _doc_history_example()
    assert set(example) == set(doc)
    point = example["points"][0]
    assert set(point) == set(doc["points"][0])
    assert isinstance(point["value"], float) and isinstance(point["index"], int)
