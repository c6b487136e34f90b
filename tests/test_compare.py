"""`coactbench compare` of runs: E_n by hand, the flag above 1, the overlaid figure; bad input exits 2."""

from __future__ import annotations

import json
import math

from coactbench.cli import main
from tests.catalog.conftest import write_run


def test_runs_side_by_side_with_en_by_hand(tmp_path, capsys):
    a = write_run(
        tmp_path / "a.h5", results={"dc_gain": (0.950, "", [0.948, 0.952]), "delay_s": (0.007, "s", [0.0069, 0.0071])}
    )
    b = write_run(
        tmp_path / "b.h5",
        results={"dc_gain": (0.957, "", [0.954, 0.960]), "delay_s": (0.00705, "s", [0.00695, 0.00715])},
    )
    out = tmp_path / "cmp.html"
    capsys.readouterr()
    assert main(["compare", str(a), str(b), "-o", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    rows = {r["name"]: r["cells"][1] for r in json.loads(captured.out)["results"]}
    # dc_gain: |0.950 - 0.957| / sqrt(0.002² + 0.003²) = 0.007 / 0.0036056 = 1.941: significant
    assert math.isclose(rows["dc_gain"]["en"], 0.007 / math.sqrt(0.002**2 + 0.003**2), rel_tol=1e-9)
    assert rows["dc_gain"]["significant"] and math.isclose(rows["dc_gain"]["difference"], 0.007, rel_tol=1e-9)
    # delay_s: 0.00005 / sqrt(0.0001² + 0.0001²) = 0.354: not
    assert math.isclose(rows["delay_s"]["en"], 0.00005 / math.sqrt(2e-8), rel_tol=1e-6)
    assert not rows["delay_s"]["significant"]
    assert "dc_gain" in captured.err and "E_n 1.94 > 1" in captured.err and "delay_s" not in captured.err
    assert out.read_text().count("<svg") == 2  # the mls runs overlaid, and the results


def test_an_unanalysed_run_and_a_single_entry_are_refused(tmp_path, capsys):
    a = write_run(tmp_path / "a.h5", results={"dc_gain": (0.95, "", None)})
    b = write_run(tmp_path / "b.h5")
    assert main(["compare", str(a), str(b), "-o", str(tmp_path / "c.html")]) == 2
    assert "b.h5: its analysis is missing; run `coactbench analyze" in capsys.readouterr().err
    assert main(["compare", str(a), "-o", str(tmp_path / "c.html")]) == 2
    assert "at least two" in capsys.readouterr().err
    assert not (tmp_path / "c.html").exists()


def test_history_with_too_few_values_is_refused(tmp_path, capsys):
    write_run(tmp_path / "runs" / "a.h5", results={"dc_gain": (0.95, "", None)}) if (
        tmp_path / "runs"
    ).mkdir() is None else None
    db = str(tmp_path / "c.sqlite")
    assert main(["catalog", "index", str(tmp_path / "runs"), "--db", db]) == 0
    capsys.readouterr()
    assert main(["history", "dc_gain", "--db", db, "-o", str(tmp_path / "h.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dc_gain: 1 value(s) in the catalog; a history needs at least 2" in err[0]
    assert not (tmp_path / "h.html").exists()


def test_the_table_names_the_kind_once_and_keeps_each_unit_with_its_number(tmp_path, capsys, monkeypatch):
    """At a terminal's 80 columns: the one kind in the title, every result name whole on its line, and the unit
    beside each value and difference (no unit column to crowd the names)."""
    monkeypatch.setenv("COLUMNS", "80")
    long = "residual_crosscorr_worst"
    a = write_run(tmp_path / "a.h5", results={"delay_s": (0.007, "s", [0.0069, 0.0071]), long: (0.36, "", None)})
    b = write_run(tmp_path / "b.h5", results={"delay_s": (0.00705, "s", [0.00695, 0.00715]), long: (0.37, "", None)})
    capsys.readouterr()
    assert main(["compare", str(a), str(b), "-o", str(tmp_path / "cmp.html")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"mls: compared with 1: {a}"
    table = [line for line in lines if line[:1] in "┏┃┡│└"]
    assert table and max(len(line) for line in table) <= 80
    (delay,) = [line for line in table if "│ delay_s " in line]
    assert "0.007 ± 0.0001" in delay and "5e-05 s" in delay  # the value's unit may wrap to the next line
    assert any(f"│ {long} " in line for line in table)
    assert not any("…" in line for line in table)
