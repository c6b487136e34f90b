"""Sweeps (coactbench/sweep.py): a small z_width grid on a real process pool and a real Dask
LocalCluster (the same seeds give the same files), run in order, stopped, and with a point that fails."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import h5py
import pytest

from coactbench.cli import main
from coactbench.errors import InputError
from coactbench.protocol import protocol_from_text
from coactbench.storage import read_run
from coactbench.sweep import SUMMARY, read_summary, run_sweep

REPO = Path(__file__).resolve().parents[1]
SMALL = """\
kind: z_width
name: zw-small
settle_s: 0.05
wall_deg: 2
operator: {hold_s: 0.8}
stiffness_n_per_mm: [0.5, 3.0]
damping_n_s_per_m: [0]
grips:
  light: {mass_kg: 0.1, stiffness_n_per_mm: 1.0, damping_n_s_per_m: 1.0}
rigid: true
"""


@pytest.fixture(scope="module")
def small(paper_rig):
    return protocol_from_text(SMALL, paper_rig.config, "small.yaml")


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory, small, paper_rig):
    seen = []
    result = run_sweep(
        small, paper_rig, tmp_path_factory.mktemp("pool") / "zw", seed=7, workers=2, progress=seen.append
    )
    return result, seen


def _by_label(points):
    return {p["label"]: p for p in points}


def test_a_pool_sweep_writes_a_run_per_point_and_a_summary(pool_sweep):
    result, seen = pool_sweep
    assert result.status == "complete", result.reason
    doc = read_summary(result.folder)
    assert doc["status"] == "complete" and doc["runner"] == "pool of 2"
    points = _by_label(doc["points"])
    assert set(points) == {"p000_K0p5_B0_light", "p001_K3_B0_light", "p002_rigid_B0_light"}
    for p in points.values():
        run = read_run(result.folder / p["file"])  # a real HDF5 file, read back with h5py
        assert run.status == "complete" and run.samples_sha256 == p["samples_sha256"]
        assert int(run.attrs["seed"]) == 7 + p["index"]
    # progress: points done, running and left, ending with all done
    assert seen[-1].done == 3 and seen[-1].running == 0 and seen[-1].left == 0
    assert all(s.done + s.running + s.left == 3 for s in seen)


def test_the_verdicts_and_the_map(pool_sweep):
    result, _ = pool_sweep
    points = _by_label(result.points)
    soft, stiff, rigid = (
        points[k]["results"] for k in ("p000_K0p5_B0_light", "p001_K3_B0_light", "p002_rigid_B0_light")
    )
    assert soft["stable"]["value"] is False and soft["why"]["value"]
    assert stiff["stable"]["value"] is True and stiff["passive"]["value"] is True
    assert rigid["stable"]["value"] is True and rigid["passive"]["value"] is True
    r = result.results
    assert r["rigid_stable"]["value"] is True and r["rigid_passive"]["value"] is True
    assert r["smallest_stable_k_n_per_mm"]["value"] == 3.0
    (row,) = r["boundary"]["value"]
    assert row["measured_max_unstable_k_n_per_mm"] == 0.5 and row["measured_min_stable_k_n_per_mm"] == 3.0
    # the model's K_min for this grip (about 1.02 N/mm) lies within the grid's bracket
    assert row["within_bracket"] is True
    table = {t["index"]: t for t in r["points"]["value"]}
    assert table[0]["predicted_stable"] is False and table[1]["predicted_stable"] is True


def test_a_dask_cluster_gives_the_pools_files(tmp_path, small, paper_rig, pool_sweep):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        result = run_sweep(small, paper_rig, tmp_path / "zw", seed=7, scheduler=cluster.scheduler_address)
    assert result.status == "complete", result.reason
    pool = _by_label(pool_sweep[0].points)
    for label, p in _by_label(result.points).items():
        assert p["samples_sha256"] == pool[label]["samples_sha256"]
        with h5py.File(tmp_path / "zw" / p["file"], "r") as f:
            assert f.attrs["samples_sha256"] == pool[label]["samples_sha256"]
        assert p["results"] == pool[label]["results"]
    assert read_summary(result.folder)["runner"].startswith("dask ")


def test_in_order_with_a_point_that_fails(tmp_path, small, paper_rig, monkeypatch):
    import coactbench.runner as runner

    real = runner.run_protocol

    def flaky(loaded, rig, devices, path, **kw):
        if loaded.model.point.index == 1:
            devices.close()
            raise RuntimeError("the point's board stopped answering")
        return real(loaded, rig, devices, path, **kw)

    monkeypatch.setattr(runner, "run_protocol", flaky)
    result = run_sweep(small, paper_rig, tmp_path / "zw", seed=7, workers=1)
    assert result.status == "failed"
    assert "point 1 (p001_K3_B0_light) failed" in result.reason and "2 of 3 points done" in result.reason
    doc = json.loads((tmp_path / "zw" / SUMMARY).read_text())
    assert doc["status"] == "failed" and doc["reason"] == result.reason
    statuses = [p["status"] for p in doc["points"]]
    assert statuses == ["complete", "failed", "pending"]
    assert (tmp_path / "zw" / doc["points"][0]["file"]).exists()


def test_ctrl_c_between_points_keeps_the_finished_ones(tmp_path, small, paper_rig):
    def progress(at):
        if at.done == 1 and at.running == 0:
            os.kill(os.getpid(), signal.SIGINT)  # taken as a request: the sweep stops before the next point

    result = run_sweep(small, paper_rig, tmp_path / "zw", seed=7, workers=1, progress=progress)
    assert result.status == "interrupted" and "Ctrl-C" in result.reason
    doc = read_summary(tmp_path / "zw")
    assert [p["status"] for p in doc["points"]] == ["complete", "pending", "pending"]
    assert doc["status"] == "interrupted"


def test_a_sweep_never_overwrites(tmp_path, small, paper_rig):
    (tmp_path / "zw").mkdir()
    with pytest.raises(InputError, match="already exists"):
        run_sweep(small, paper_rig, tmp_path / "zw", seed=7)


def test_the_run_command_runs_a_sweep_into_a_folder(tmp_path, capsys):
    protocol = tmp_path / "small.yaml"
    protocol.write_text(SMALL.replace("stiffness_n_per_mm: [0.5, 3.0]", "stiffness_n_per_mm: [3.0]"))
    out = tmp_path / "sweep"
    assert main(["run", str(protocol), "--rig", "paper-usm-linear", "-o", str(out), "--workers", "1", "-q"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert read_summary(out)["status"] == "complete"
    # -o FILE.h5 names a run file: a sweep, which writes a folder, says so and writes nothing
    assert main(["run", str(protocol), "-o", str(tmp_path / "zw.h5"), "-q"]) == 2
    said = capsys.readouterr().err
    assert "is a sweep, one run file per point in a folder: give -o the folder" in said
    assert not (tmp_path / "zw").exists() and not (tmp_path / "zw.h5").exists()
    # --workers on one run is bad input: one sentence, exit 2, nothing written
    step = tmp_path / "step.out"
    assert main(["run", str(REPO / "protocols" / "step.yaml"), "-o", str(step), "--workers", "2"]) == 2
    assert "is one run, not a sweep" in capsys.readouterr().err and not step.exists()


def test_the_report_draws_the_z_width_map_once_per_sweep(pool_sweep, tmp_path, capsys):
    result, _ = pool_sweep
    first, second = (result.folder / p["file"] for p in result.points[:2])
    assert main(["analyze", str(first), str(second)]) == 0
    html = tmp_path / "report.html"
    assert main(["report", str(first), str(second), "-o", str(html)]) == 0
    text = html.read_text()
    assert text.count("Z-width: the admittance walls rendered stably") == 1
    assert "predicted (poles)" in text and "measured boundary" in text and "rigid wall, paper" in text


def test_the_pool_predicts_beside_the_points_and_agrees_with_the_loop(
    tmp_path, small, paper_rig, pool_sweep, monkeypatch
):
    """On a pool the model's side (poles, K_min) is a job of its own: the sweep's results are the same as
    when this process predicts after the points (workers=1), and this process never predicts."""
    from coactbench.kinds import z_width

    in_order = run_sweep(small, paper_rig, tmp_path / "in-order", seed=7, workers=1)
    assert in_order.results == pool_sweep[0].results

    def refuse(*_args):
        raise AssertionError("the prediction was made in the parent process")

    monkeypatch.setattr(z_width, "predict", refuse)  # the workers, forked by the fork server, keep theirs
    again = run_sweep(small, paper_rig, tmp_path / "pool", seed=7, workers=2)
    assert again.status == "complete" and again.results == pool_sweep[0].results


def test_show_of_a_sweep_folder_says_how_it_ended_and_its_results(pool_sweep, tmp_path, capsys):
    result, _ = pool_sweep
    assert main(["show", str(result.folder)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert f"sweep zw-small (z_width): complete; {len(result.points)} of {len(result.points)} points complete" in out
    assert "seed 7, pool of 2" in out and "Z-width boundary: min stable K (N/mm)" in out
    assert f"{result.folder}: {len(result.points)} run file(s)" in out
    assert main(["show", str(result.folder), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["sweep"]["points_complete"] == len(result.points) and doc["sweep"]["status"] == "complete"
    assert "boundary" in doc["sweep"]["results"] and "points" not in doc["sweep"]["results"]  # the runs are listed
    assert len(doc["runs"]) == len(result.points)
    # the folder it is in (runs/, as `run` makes it) names it beside its own runs
    assert main(["show", str(result.folder.parent)]) == 0
    n = len(result.points)
    assert f"{result.folder}/: a sweep, complete, {n} of {n} points complete" in capsys.readouterr().out.splitlines()
    # a summary it cannot read is said, and the folder's runs are still listed
    copy = tmp_path / "zw"
    shutil.copytree(result.folder, copy)
    (copy / SUMMARY).write_text("{not json", encoding="utf-8")
    assert main(["show", str(copy)]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert out.startswith(f"note: {copy / SUMMARY}: cannot read the sweep summary") and "run file(s)" in out


def test_a_cluster_that_cannot_be_reached_is_one_sentence_and_writes_nothing(tmp_path, small, paper_rig, monkeypatch):
    import distributed

    def refused(address, timeout):  # what Client raises after its timeout when nothing listens there
        raise OSError(f"Timed out trying to connect to {address} after {timeout} s")

    monkeypatch.setattr(distributed, "Client", refused)
    with pytest.raises(InputError) as exc:
        run_sweep(small, paper_rig, tmp_path / "zw", seed=0, scheduler="tcp://127.0.0.1:9")
    assert str(exc.value) == (
        "--scheduler: cannot reach the Dask scheduler at tcp://127.0.0.1:9 "
        "(Timed out trying to connect to tcp://127.0.0.1:9 after 10 s)"
    )
    assert not list(tmp_path.iterdir())
