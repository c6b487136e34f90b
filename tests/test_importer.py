"""Every kind's analysis works on imported data: a sim run written out as CSV by plain code and
brought back with `coactbench import` gives the same results as the run itself."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coactbench.cli import main
from coactbench.storage import read_run

KEYS = {
    "step": ("step", ("delay_s", "overshoot_percent", "steady_state_error_percent")),
    "free": ("free_space", ("back_driving_force_max_n", "coulomb_friction_n")),
    "sweep": ("clearance_sweep", ("clearance_slope", "r_squared", "model_slope")),
    "wall": ("virtual_wall", ("zero_penetration_force_n", "stiffness_resolution_bound_n_per_mm", "max_penetration_mm")),
}


def _write_csv(run, path):
    s = run.samples
    with path.open("w") as f:
        f.write("Time (s),Setpoint,Motor angle,Link angle,Fx,Fy,Fz\n")
        for row in zip(s["t"], s["command"], s["constraint"], s["link"], *s["force"].T):
            f.write(",".join(f"{v:.9g}" for v in row) + "\n")


@pytest.mark.parametrize("example", list(KEYS))
def test_imported_run_analyses_like_the_original(example, example_run, tmp_path, capsys):
    kind, keys = KEYS[example]
    original = example_run(example)
    csv_path = tmp_path / f"{example}.csv"
    _write_csv(read_run(original), csv_path)
    out = tmp_path / f"{example}-imported.h5"
    mapping = ["Time (s)=t", "Setpoint=command", "Motor angle=constraint", "Link angle=link",
               "Fx=force_x", "Fy=force_y", "Fz=force_z"]
    args = ["import", str(csv_path), "--kind", kind, "-o", str(out)]
    for m in mapping:
        args += ["--map", m]
    assert main(args) == 0
    capsys.readouterr()
    codes = []
    docs = []
    for path in (original, out):
        codes.append(main(["analyze", str(path), "--json"]))
        docs.append(json.loads(capsys.readouterr().out)["analyses"][0])
    assert codes[1] == 0  # imported runs carry no limits
    direct, imported = (d["results"] for d in docs)
    assert docs[1]["kind"] == kind
    for key in keys:
        assert imported[key]["value"] == pytest.approx(direct[key]["value"], rel=0.02), key
    run = read_run(out)
    assert run.attrs["device"] == "import"
    np.testing.assert_allclose(run.samples["link"], read_run(original).samples["link"], atol=1e-9)


def test_missing_force_axes_read_as_zero(tmp_path, capsys):
    rows = ["t,link,force_z"] + [f"{k * 0.001:.3f},{0.022 * (k // 10)},{0.3}" for k in range(200)]
    csv_path = tmp_path / "free.csv"
    csv_path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "free.h5"
    assert main(["import", str(csv_path), "--kind", "free_space", "-o", str(out)]) == 0
    run = read_run(out)
    assert np.all(run.samples["force"][:, :2] == 0) and np.all(run.samples["force"][:, 2] == 0.3)
    assert any("absent in the CSV, recorded as 0: command, constraint, force_x, force_y" in e.message for e in run.events)


def test_bad_mapping_is_input_error(tmp_path, capsys):
    csv_path = tmp_path / "x.csv"
    csv_path.write_text("a,b\n1,2\n")
    assert main(["import", str(csv_path), "--kind", "mls", "--map", "a=time", "-o", str(tmp_path / "x.h5")]) == 2
    assert "'time' is not a column coactbench knows" in capsys.readouterr().err
    assert main(["import", str(csv_path), "--kind", "mls", "--map", "zz=t", "-o", str(tmp_path / "x.h5")]) == 2
    assert "does not have" in capsys.readouterr().err
    assert main(["import", str(csv_path), "--kind", "bogus", "-o", str(tmp_path / "x.h5")]) == 2
    assert not (tmp_path / "x.h5").exists()


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=5),
                  st.integers(-5, 5).map(str))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=st.lists(st.sampled_from(["t", "command", "constraint", "link", "force_z", "x", "t"]), min_size=1,
                       max_size=5),
       rows=st.lists(st.lists(cells, min_size=0, max_size=6), max_size=40))
def test_arbitrary_csv_is_a_run_or_one_clear_error(tmp_path_factory, header, rows):
    from coactbench.errors import InputError
    from coactbench.importer import import_csv
    from coactbench.rig import load_rig

    folder = tmp_path_factory.mktemp("fuzz")
    csv_path = folder / "data.csv"
    csv_path.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    out = folder / "run.h5"
    try:
        import_csv(csv_path, "mls", out, load_rig(), mapping={})
    except InputError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(f"{csv_path}:"), message
        assert not out.exists()
    else:
        assert read_run(out).n >= 20
