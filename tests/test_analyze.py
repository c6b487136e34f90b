"""`analyze` on real run files: numbers against the rig's T(s), the simulator's truth, and
data made by independent code (scipy.signal.lsim) brought in with `import`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal

from coactbench.analysis.sysid import fit_percent
from coactbench.analyze import judge
from coactbench.cli import main
from coactbench.kinds.base import Limit, Result
from coactbench.protocol import load_protocol
from coactbench.rig import load_rig
from coactbench.storage import analysis_path, read_run
from tests.conftest import PROTOCOLS as PROTOCOLS_DIR

PAPER = {"num": [179.2, 41386.0], "den": [1.0, 240.4, 43170.0], "delay_s": 0.007}


def _second_order(tf):
    wn = math.sqrt(tf["den"][2])
    return tf["num"][-1] / tf["den"][-1], wn / (2 * math.pi), tf["den"][1] / (2 * wn)


def _check_model(results, tf):
    gain, fn_hz, zeta = _second_order(tf)
    assert results["dc_gain"]["value"] == pytest.approx(gain, rel=0.01)
    assert results["natural_frequency_hz"]["value"] == pytest.approx(fn_hz, rel=0.02)
    assert results["damping_ratio"]["value"] == pytest.approx(zeta, rel=0.05)
    assert results["delay_s"]["value"] == pytest.approx(tf["delay_s"], abs=0.0005)
    lo, hi = results["dc_gain"]["ci95"]
    assert lo < results["dc_gain"]["value"] < hi


def test_mls_run_recovers_the_rigs_transfer_function(example_run, capsys):
    path = example_run("mls")
    assert main(["analyze", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["analyses"][0]
    assert doc == json.loads(analysis_path(path).read_text())
    results = doc["results"]
    _check_model(results, PAPER)
    # the best any model can do on these data: the noise-free plant output of /truth
    run = read_run(path)
    n_est = results["estimation_samples"]["value"]
    start = int(round(results["excitation_start_s"]["value"] * 1000))
    y = run.samples["constraint"][start:]
    truth = run.truth["constraint"][start:]
    best = fit_percent(y[n_est:], truth[n_est:])
    assert results["fit_percent"]["value"] >= best - 1.0
    assert doc["verdicts"]["fit_percent"]["outcome"] == "pass"
    assert doc["samples_sha256"] == run.attrs["samples_sha256"]


def _lsim_data(tf, seed=4, ts=1e-3, noise_deg=0.01, res_deg=0.022):
    """MLS data through a plant with scipy.signal.lsim: held command, delay, quantised, noisy; (t, u, y, y_true)."""
    from coactbench.analysis.signals import mls_sequence

    rng = np.random.default_rng(seed)
    seq = np.tile(mls_sequence(5), 8) * 2.0
    hold = 12  # samples per shift (12 ms)
    u = np.repeat(seq, hold)
    fine = 10
    t_fine = np.arange(u.size * fine) * ts / fine
    u_fine = np.repeat(u, fine)
    d = int(round(tf["delay_s"] / (ts / fine)))
    u_del = np.concatenate([np.zeros(d), u_fine[:-d]])
    _, y_fine, _ = signal.lsim(signal.lti(tf["num"], tf["den"]), u_del, t_fine)
    y_true = y_fine[::fine]
    y = np.round((y_true + rng.normal(0, noise_deg, y_true.size)) / res_deg) * res_deg
    return np.arange(u.size) * ts, u, y, y_true


def _lsim_csv(tmp_path, tf, **kwargs):
    t, u, y, y_true = _lsim_data(tf, **kwargs)
    path = tmp_path / "legacy_log.csv"
    with path.open("w") as f:
        f.write("time [s],setpoint,usm_angle,comment\n")
        for row in zip(t, u, y):
            f.write(f"{row[0]:.6f},{row[1]:.6f},{row[2]:.6f},x\n")
    return path, y, y_true


def test_imported_lsim_data_of_another_plant(tmp_path, capsys):
    other = {"num": [50.0, 20000.0], "den": [1.0, 150.0, 25000.0], "delay_s": 0.004}
    csv_path, y, y_true = _lsim_csv(tmp_path, other)
    out = tmp_path / "imported.h5"
    assert (
        main(
            [
                "import",
                str(csv_path),
                "--kind",
                "mls",
                "--map",
                "time [s]=t",
                "--map",
                "setpoint=command",
                "--map",
                "usm_angle=constraint",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    run = read_run(out)
    assert run.attrs["device"] == "import" and run.attrs["kind"] == "mls"
    np.testing.assert_allclose(run.samples["constraint"], y)
    capsys.readouterr()
    assert main(["analyze", str(out), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["analyses"][0]["results"]
    _check_model(results, other)
    n_est = results["estimation_samples"]["value"]
    best = fit_percent(y[n_est:], y_true[n_est:])
    assert results["fit_percent"]["value"] >= best - 1.0


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_imported_matlab_file_of_another_plant(tmp_path, capsys, version):
    """A MATLAB workspace as a lab's scripts save it: a struct (v5) or HDF5 datasets (-v7.3)."""
    import h5py
    from scipy import io

    other = {"num": [50.0, 20000.0], "den": [1.0, 150.0, 25000.0], "delay_s": 0.004}
    t, u, y, _y_true = _lsim_data(other, seed=6)
    path = tmp_path / "session.mat"
    if version == "5":
        io.savemat(path, {"log": {"time": t, "setpoint": u, "usm": y}, "notes": "rig 2"})
    else:
        with h5py.File(path, "w", userblock_size=512) as f:  # MATLAB's layout: row vectors, a 512-byte header
            for name, values in (("time", t), ("setpoint", u), ("usm", y)):
                f.create_dataset(f"log/{name}", data=values.reshape(1, -1)).attrs["MATLAB_class"] = np.bytes_("double")
    out = tmp_path / "imported.h5"
    assert (
        main(
            [
                "import",
                str(path),
                "--kind",
                "mls",
                "--map",
                "log.time=t",
                "--map",
                "log.setpoint=command",
                "--map",
                "log.usm=constraint",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    np.testing.assert_allclose(read_run(out).samples["constraint"], y)
    capsys.readouterr()
    assert main(["analyze", str(out), "--json"]) == 0
    _check_model(json.loads(capsys.readouterr().out)["analyses"][0]["results"], other)


@pytest.mark.parametrize(
    "body, line, field, what",
    [
        ("t,command,constraint\n0,0,0\n0.001,1,x\n", 3, "constraint", "is not a number"),
        ("t,command,constraint\n0,0,0\n0.001,nan,0\n", 3, "command", "not a finite number"),
        ("t,command,constraint\n0,0,0\n0.001,1,\n", 3, "constraint", "is empty"),
        ("t,command\n0,0\n0.001,1\n", 1, "constraint", "needs column"),
        ("t,command,constraint,constraint\n0,0,0,0\n", 1, "constraint", "two columns"),
        ("", 1, "header", "empty"),
    ],
)
def test_bad_csv_is_one_clear_error_and_writes_nothing(tmp_path, capsys, body, line, field, what):
    # enough good rows after the bad one that the row count is not what fails
    width = body.split("\n")[0].count(",")
    rows = body + "".join(f"{0.002 + i * 0.001:.3f}" + ",0" * width + "\n" for i in range(30)) if body else ""
    csv_path = tmp_path / "bad.csv"
    csv_path.write_text(rows)
    out = tmp_path / "bad.h5"
    assert main(["import", str(csv_path), "--kind", "mls", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith(f"error: {csv_path}:{line}: {field}: ") and what in err, err
    assert not out.exists()


def test_non_monotonic_time_is_named_by_line(tmp_path, capsys):
    lines = ["t,command,constraint"] + [f"{i * 0.001:.3f},0,0" for i in range(30)]
    lines[12] = "0.005,0,0"
    csv_path = tmp_path / "time.csv"
    csv_path.write_text("\n".join(lines) + "\n")
    assert main(["import", str(csv_path), "--kind", "step", "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert f"{csv_path}:13: t: time does not increase" in err
    assert not (tmp_path / "x.h5").exists()


def test_unreadable_or_foreign_run_file_exits_2(tmp_path, capsys):
    bogus = tmp_path / "bogus.h5"
    bogus.write_text("not hdf5")
    assert main(["analyze", str(bogus)]) == 2
    assert "not a readable HDF5 file" in capsys.readouterr().err
    assert not analysis_path(bogus).exists()


def _analyze(path, capsys, expect=0):
    capsys.readouterr()
    assert main(["analyze", str(path), "--json"]) == expect
    return json.loads(capsys.readouterr().out)["analyses"][0]


def test_step_run_metrics(example_run, capsys):
    r = _analyze(example_run("step"), capsys)["results"]
    assert r["delay_s"]["value"] == pytest.approx(0.007, abs=0.001)
    assert r["overshoot_percent"]["value"] == pytest.approx(19.0, abs=1.0)
    assert r["steady_state_error_percent"]["value"] == pytest.approx(4.1, abs=0.5)
    assert r["peak_time_s"]["value"] == pytest.approx(0.020, abs=0.0015)
    assert len(r["steps"]["value"]) == 10


def test_clearance_sweep_slope_against_the_model_with_the_command_loop(example_run, capsys):
    r = _analyze(example_run("sweep"), capsys)["results"]
    assert r["r_squared"]["value"] >= 0.97
    assert r["model_slope"]["value"] == pytest.approx(0.0452, abs=0.0005)
    assert r["model_slope_paper"]["value"] == pytest.approx(0.0425, abs=0.0005)
    assert r["clearance_slope"]["value"] == pytest.approx(r["model_slope"]["value"], rel=0.10)
    # the line's collision amplitude agrees with the model's and with the first recorded contact's cycle (36 deg)
    assert r["collision_amplitude_deg"]["value"] == pytest.approx(
        r["predicted_collision_amplitude_deg"]["value"], rel=0.05
    )
    assert 32 < r["collision_amplitude_deg"]["value"] <= 36.5


def test_back_driving_force_against_the_truth(example_run, capsys):
    path = example_run("free")
    r = _analyze(path, capsys)["results"]
    run = read_run(path)
    free = run.samples["mode"] == 0
    truth_max = np.abs(run.truth["hand_force"][free]).max()
    assert r["back_driving_force_max_n"]["value"] == pytest.approx(truth_max, rel=0.05)
    assert r["back_driving_force_max_n"]["value"] < 0.4  # the paper's "less than 0.4 N"
    assert r["coulomb_friction_n"]["value"] == pytest.approx(0.28, rel=0.05)  # the rig's sim.coulomb_friction_n
    assert r["viscous_damping_n_s_per_m"]["value"] == pytest.approx(0.6, rel=0.10)  # sim.viscous_damping_n_s_per_m
    # the link's inertia at the tip, J/r² = 1693.63 kg·mm² / (160 mm)² = 0.0662 kg: the slow hand accelerates
    # little, so a noisy acceleration would bias this low; the regression's longer window keeps it honest
    mass = r["apparent_mass_kg"]
    assert mass["value"] == pytest.approx(0.0662, rel=0.10)
    assert mass["ci95"][0] <= 0.0662 <= mass["ci95"][1]
    assert r["contacts"]["value"] == 0


def test_wall_analysis_and_eq11_note(example_run, capsys):
    doc = _analyze(example_run("wall"), capsys)
    r = doc["results"]
    assert r["tip_resolution_mm"]["value"] == pytest.approx(0.0614, abs=0.0001)
    force = r["zero_penetration_force_n"]["value"]
    assert force == pytest.approx(4.0, abs=0.5)
    assert r["stiffness_resolution_bound_n_per_mm"]["value"] == pytest.approx(force / 0.061436, rel=1e-3)
    assert r["placement_error_deg"]["value"] == pytest.approx(-0.35, abs=0.03)
    assert r["slip_t_s"]["value"] > r["contact_t_s"]["value"]
    assert any("61.5" in n and "0.065" in n for n in doc["notes"])


def test_finite_contact_stiffness_is_recovered_by_regression(tmp_path, capsys, paper_rig):
    rig_text = paper_rig.text.replace("contact_stiffness_n_per_mm: 2000.0", "contact_stiffness_n_per_mm: 5.0")
    assert rig_text != paper_rig.text
    rig = tmp_path / "soft.yaml"
    rig.write_text(rig_text)
    out = tmp_path / "soft.h5"
    assert main(["run", str(PROTOCOLS_DIR / "wall.yaml"), "--rig", str(rig), "-o", str(out), "-q"]) == 0
    doc = _analyze(out, capsys, expect=3)  # wall.yaml asks for >= 40 N/mm: this rig fails it
    assert doc["verdicts"]["stiffness_resolution_bound_n_per_mm"]["outcome"] == "fail"
    assert doc["results"]["stiffness_regression_n_per_mm"]["value"] == pytest.approx(5.0, rel=0.05)


def test_a_failed_limit_exits_3_and_still_writes_the_analysis(tmp_path, capsys):
    protocol = tmp_path / "strict.yaml"
    protocol.write_text(
        (PROTOCOLS_DIR / "free.yaml")
        .read_text()
        .replace("back_driving_force_max_n: {max: 0.5, marginal: 0.05}", "back_driving_force_max_n: {max: 0.1}")
        .replace("duration_s: 30", "duration_s: 5")
    )
    out = tmp_path / "strict.h5"
    assert main(["run", str(protocol), "-o", str(out), "-q"]) == 0
    doc = _analyze(out, capsys, expect=3)
    assert doc["verdicts"]["back_driving_force_max_n"]["outcome"] == "fail"
    assert analysis_path(out).exists()


def test_an_aborted_run_is_analyzed_with_a_warning(tmp_path, capsys):
    protocol = tmp_path / "tight.yaml"
    protocol.write_text((PROTOCOLS_DIR / "wall.yaml").read_text() + "safety: {max_force_n: 2.5}\n")
    out = tmp_path / "tight.h5"
    assert main(["run", str(protocol), "-o", str(out), "-q"]) == 1
    capsys.readouterr()
    # a run that did not finish is never a pass: exit 3 unless --allow-incomplete
    assert main(["analyze", str(out)]) == 3
    captured = capsys.readouterr()
    assert "status is aborted" in captured.err
    assert "incomplete: " in captured.err and "--allow-incomplete" in captured.err
    doc = json.loads(analysis_path(out).read_text())
    assert doc["status"] == "aborted" and doc["warnings"][0].startswith("the run's status is aborted")
    assert {v["outcome"] for v in doc["verdicts"].values()} <= {"incomplete", "fail"}
    assert main(["analyze", str(out), "--allow-incomplete"]) == 0


def test_no_argument_analyses_only_runs_lacking_a_current_analysis(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(PROTOCOLS_DIR / "step.yaml"), "-q"]) == 0
    assert main(["analyze"]) == 0
    first = capsys.readouterr().out
    assert "wrote runs/" in first
    assert main(["analyze"]) == 0
    assert "nothing to analyse" in capsys.readouterr().out
    # a stale analysis (from other samples) is redone
    target = next((tmp_path / "runs").glob("*.analysis.json"))
    doc = json.loads(target.read_text())
    doc["samples_sha256"] = "0" * 64
    target.write_text(json.dumps(doc))
    assert main(["analyze"]) == 0
    assert "wrote runs/" in capsys.readouterr().out


def test_overall_outcome_is_the_worst():
    from coactbench.analyze import overall_outcome

    assert overall_outcome({}) == "none"
    assert overall_outcome({"a": {"outcome": "pass"}, "b": {"outcome": "marginal"}}) == "marginal"
    assert overall_outcome({"a": {"outcome": "fail"}, "b": {"outcome": "marginal"}}) == "fail"


def test_a_step_limit_is_judged_on_every_step_and_names_the_worst(example_run, tmp_path, capsys):
    """On the linear rig the steps' errors are 3.2-4.3 %: their median (3.8 %) passes 4.1 %, four steps do not."""
    run = read_run(example_run("step"))
    loaded = load_protocol(PROTOCOLS_DIR / "step.yaml", load_rig("paper-usm-linear").config)
    analyzed = loaded.kind.analyze(run, loaded.model, load_rig("paper-usm-linear").config)
    errors = [s["steady_state_error_percent"] for s in analyzed.results["steps"].value]
    assert analyzed.results["steady_state_error_percent"].value < 4.1 < max(errors)
    limit = Limit(max=4.1)
    (verdict,) = judge(analyzed.results, {"steady_state_error_percent": limit}).values()
    assert verdict.outcome == "fail"
    worst = int(np.argmax(errors)) + 1
    assert verdict.why.startswith(f"step {worst} (") and f"{max(errors):.4g} %" in verdict.why
    assert verdict.statistic == "each of the 10 values it summarises (the median of 10 steps)"
    # a single-valued result is judged on the value, and says so
    (plain,) = judge({"x": Result(1.0, "N")}, {"x": Limit(max=2)}).values()
    assert (plain.outcome, plain.statistic) == ("pass", "the value")


def test_an_incomplete_run_is_never_a_pass():
    from coactbench.analyze import overall_outcome

    results = {"x": Result(1.0, "N")}
    (verdict,) = judge(results, {"x": Limit(max=2)}, complete=False).values()
    assert verdict.outcome == "incomplete" and "did not finish" in verdict.why
    (failed,) = judge(results, {"x": Limit(max=0.5)}, complete=False).values()
    assert failed.outcome == "fail"  # a failure stays a failure
    assert overall_outcome({}, "aborted") == "incomplete"  # no limits, and still not a pass
    assert overall_outcome({"x": {"outcome": "fail"}}, "aborted") == "fail"


# --- analyze --jobs: how the work is shared out (the results' equality is tests/commands/test_parallel_cmd.py)


def _where(item: int) -> tuple[int, int]:
    """In a worker or here: the item and the process that computed it."""
    import os

    return item, os.getpid()


def test_map_in_order_keeps_the_order_and_computes_here_only_what_it_may():
    import os

    from coactbench.pool import map_in_order

    items = list(range(8))
    here = [i % 3 == 0 for i in items]
    out = list(map_in_order(_where, items, jobs=2, costs=[i % 4 for i in items], here=here))
    assert [i for i, _ in out] == items
    assert all(here[i] for i, pid in out if pid == os.getpid())  # the others only on the pool


def test_map_in_order_hands_the_pool_the_costliest_first(monkeypatch):
    """Heaviest first (stable among equals), whatever the items' order, which the results keep."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from coactbench import pool

    ran: list[int] = []

    def record(item: int) -> int:
        ran.append(item)
        return item * 10

    monkeypatch.setattr(pool, "process_pool", lambda *a, **k: ThreadPoolExecutor(max_workers=1))
    costs = [1.0, 5.0, 0.5, 5.0, 2.0]
    out = list(pool.map_in_order(record, range(5), jobs=2, costs=costs, here=[False] * 5))
    assert out == [0, 10, 20, 30, 40] and ran == [1, 3, 4, 0, 2]
    assert not [t for t in threading.enumerate() if t.name == "coactbench-pool-start"]
    # what this process may take, it takes from the cheap end while the pool has handed back nothing
    ran.clear()
    gate = threading.Event()

    def slow_start(*a, **k):
        gate.wait(5)  # the fork server still importing
        return ThreadPoolExecutor(max_workers=1)

    monkeypatch.setattr(pool, "process_pool", slow_start)
    results = pool.map_in_order(record, range(5), jobs=2, costs=costs, here=[True, False, True, False, False])
    assert next(results) == 0  # item 0 and item 2 computed here, before the pool has started
    assert ran == [2, 0]
    gate.set()
    assert list(results) == [10, 20, 30, 40] and ran == [2, 0, 1, 3, 4]


def test_map_in_order_is_the_loop_when_no_pool_can_start(monkeypatch):
    from coactbench import pool

    def no_pool(*a, **k):
        raise OSError("the interpreter cannot be read")

    monkeypatch.setattr(pool, "process_pool", no_pool)
    assert list(pool.map_in_order(_where, range(4), jobs=2, here=[False] * 4))[-1][0] == 3


@pytest.mark.parametrize("kind", ["step", "wall", "sweep"])
def test_the_light_kinds_are_analysed_without_scipy(example_run, kind):
    """analyze --jobs analyses the LIGHT_KINDS in its own process while the workers' server imports scipy:
    that is only a gain if their analysis imports none of it."""
    import subprocess
    import sys

    from coactbench.commands.analyze import LIGHT_KINDS

    path = example_run(kind)
    assert read_run(path, with_truth=False, channels=()).attrs["kind"] in LIGHT_KINDS
    code = (
        "import sys; from coactbench.commands.analyze import _analysed; "
        f"out = _analysed(({str(path)!r}, False, None)); assert not isinstance(out, str), out; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'control', 'matplotlib')))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


def test_every_kind_costed_is_a_kind():
    from coactbench import kinds
    from coactbench.commands.analyze import _COST_PER_SAMPLE, LIGHT_KINDS

    assert LIGHT_KINDS <= set(_COST_PER_SAMPLE) <= set(kinds.all_kinds())


def test_named_files_are_hashed_once(example_run, tmp_path, monkeypatch, capsys):
    """`analyze FILE...` verifies every file before analysing any; the analysis then trusts that check (the file
    read again, not hashed again), unless the file changed since."""
    import shutil

    from coactbench.commands import analyze as command
    from coactbench.errors import InputError
    from coactbench.storage import reader

    paths = []
    for name in ("step", "wall"):
        paths.append(tmp_path / f"{name}.h5")
        shutil.copy(example_run(name), paths[-1])
    scans: list[str] = []
    real = reader._scan_samples
    monkeypatch.setattr(reader, "_scan_samples", lambda g, n: scans.append(str(n)) or real(g, n))
    monkeypatch.delenv("COACTBENCH_DB", raising=False)
    assert main(["analyze", "--jobs", "1", *map(str, paths)]) == 0
    capsys.readouterr()
    assert len(scans) == len(paths)
    # a file that changed after its check is checked again: here, samples edited behind a stale check
    import h5py

    run = read_run(paths[0], with_truth=False, channels=())
    checked = command._checked(run, allow_modified=False)
    assert checked is not None and checked.verified.warning is None
    with h5py.File(paths[0], "r+") as f:
        f["samples"]["command"][5] += 0.5
    with pytest.raises(InputError, match="not the ones recorded"):
        command._analyse_one(paths[0], False, checked)


def test_a_few_light_runs_are_analysed_here_whatever_jobs_says(example_run, tmp_path, monkeypatch, capsys):
    """Less work than a pool's start, none of it needing scipy: no pool (the loop, with one job)."""
    import shutil

    from coactbench import pool

    runs = tmp_path / "runs"
    runs.mkdir()
    for name in ("step", "wall", "sweep"):
        shutil.copy(example_run(name), runs / f"{name}.h5")
    asked: list[int] = []
    real = pool.map_in_order

    def spy(fn, items, *, jobs, **kw):
        asked.append(jobs)
        return real(fn, items, jobs=jobs, **kw)

    monkeypatch.setattr(pool, "map_in_order", spy)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("COACTBENCH_DB", raising=False)
    assert main(["analyze", "--jobs", "2"]) == 0
    assert asked == [1]
    shutil.copy(example_run("mls"), runs / "mls.h5")  # an MLS run: the pool, for it
    assert main(["analyze", "--jobs", "2"]) == 0
    capsys.readouterr()
    assert asked == [1, 2]


def test_a_step_run_whose_link_met_the_constraint_is_flagged_and_a_clear_one_is_not(tmp_path, paper_rig):
    """The step drives the constraint with the link off the hand. Run on the simulated rig with the wall's
    hand on the link instead (what a step over an emulator serving the wall's protocol gets), the link is
    pushed into the constraint and the analysis says when; the same step with the link off says nothing."""
    from coactbench.analysis.contact import contact_intervals
    from coactbench.analyze import analyze_run
    from coactbench.devices.sim.devices import build_sim_rig
    from coactbench.kinds import make_hand
    from coactbench.runner import run_protocol

    step = load_protocol(PROTOCOLS_DIR / "step.yaml", paper_rig.config)
    wall = load_protocol(PROTOCOLS_DIR / "wall.yaml", paper_rig.config).model
    pushed, clear = tmp_path / "pushed.h5", tmp_path / "clear.h5"
    for path, hand in (
        (pushed, make_hand(wall, paper_rig.config, 0)),
        (clear, make_hand(step.model, paper_rig.config, 0)),
    ):
        run_protocol(step, paper_rig, build_sim_rig(paper_rig.config, hand, 0), path, seed=0)
    s = read_run(pushed).samples
    gap = s["link"] - s["constraint"]
    moved = np.abs(s["link"] - s["link"][0]) > 3 * paper_rig.config.link_encoder.resolution_deg
    cfg = paper_rig.config
    want = contact_intervals(np.where(moved, gap, 0.0), cfg.geometry.max_clearance_deg, cfg.link_encoder.resolution_deg)
    assert want and s["link"].max() > 2.0  # the hand did push the link into the constraint
    warned = [w for w in analyze_run(read_run(pushed)).warnings if w.startswith("the link was moved into")]
    assert warned == [
        f"the link was moved into the constraint {len(want)} time(s) during the run (first at "
        f"{s['t'][want[0][0]]:.3f} s): this kind drives the constraint with the link off the hand or held clear, "
        "so there the response is not the USM's alone"
    ]
    # the link taken off: the constraint moves past it (a gap beyond the clearance), which is no contact
    c = read_run(clear).samples
    assert np.max(np.abs(c["link"] - c["constraint"])) > 5 * cfg.geometry.max_clearance_deg
    assert not any("moved into the constraint" in w for w in analyze_run(read_run(clear)).warnings)
