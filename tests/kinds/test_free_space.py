"""Free space: contacts are counted with the runner's rule and left out of the back-driving figures."""

from __future__ import annotations

import pytest

from coactbench.analysis.backdrive import backdrive_analysis
from coactbench.analyze import analyze_run
from coactbench.backends import open_devices
from coactbench.protocol import protocol_from_text
from coactbench.runner import run_protocol
from coactbench.storage import read_run

# the paper's controller lags 4 %: past ~36 deg the link touches the constraint
WIDE = """kind: free_space
name: free-wide
duration_s: 20
operator: {amplitude_deg: 50, max_freq_hz: 0.2}
"""


def test_contacts_are_counted_as_the_runner_saw_them_and_left_out(tmp_path, paper_rig):
    loaded = protocol_from_text(WIDE, paper_rig.config)
    path = tmp_path / "wide.h5"
    run_protocol(loaded, paper_rig, open_devices("sim", paper_rig, loaded.model, 0), path, seed=0)
    run = read_run(path)
    analysis = analyze_run(run)
    r = analysis.results
    begins = [e for e in run.events if e.code == "contact_begin"]
    assert len(begins) >= 1 and r["contacts"].value == len(begins)
    assert r["contact_excluded_s"].value > 0
    # the force at a contact is the collision's: with the contacts kept in, the figure is larger
    cfg = paper_rig.config
    s = run.samples
    everything = backdrive_analysis(
        s["t"],
        s["link"],
        s["force"][:, cfg.force_sensor.axis_index],
        cfg.geometry.link_radius_m,
        resolution_deg=cfg.link_encoder.resolution_deg,
    )
    assert r["back_driving_force_max_n"].value < everything.force_max_n
    assert any("leave out" in w for w in analysis.warnings)


def test_a_run_read_a_block_at_a_time_analyses_as_the_whole_arrays(example_run, paper_rig, monkeypatch):
    """The kind's block-wise analysis of a file-backed run against the whole-record methods on its arrays."""
    from coactbench.analysis import backdrive
    from coactbench.analysis.contact import contact_intervals

    monkeypatch.setattr(backdrive, "BLOCK_ROWS", 4096)  # the 30 s example in eight blocks
    path = example_run("free")
    lazy = read_run(path, with_truth=False, channels=())
    r = analyze_run(lazy).results
    assert set(lazy.samples) == set()  # nothing was read whole
    cfg = paper_rig.config
    s = read_run(path).samples
    contacts = contact_intervals(
        s["link"] - s["constraint"], cfg.geometry.max_clearance_deg, cfg.link_encoder.resolution_deg
    )
    assert r["contacts"].value == len(contacts)
    whole = backdrive_analysis(
        s["t"],
        s["link"],
        s["force"][:, cfg.force_sensor.axis_index],
        cfg.geometry.link_radius_m,
        resolution_deg=cfg.link_encoder.resolution_deg,
    )
    assert not contacts  # so the whole analysis needs no mask
    exact = {
        "back_driving_force_max_n": whole.force_max_n,
        "back_driving_force_rms_n": whole.force_rms_n,
        "back_driving_force_p95_n": whole.force_p95_n,
        "friction_fit_window_s": whole.regression_window_s,
        "peak_tip_speed_m_per_s": whole.speed_max_m_per_s,
    }
    assert {k: r[k].value for k in exact} == exact
    # the regression from block QR factors: the whole least squares to rounding
    assert r["coulomb_friction_n"].value == pytest.approx(whole.coulomb_friction_n, rel=1e-9)
    assert r["viscous_damping_n_s_per_m"].value == pytest.approx(whole.viscous_damping_n_s_per_m, rel=1e-9)
    assert r["apparent_mass_kg"].value == pytest.approx(whole.apparent_mass_kg, rel=1e-9)
    assert r["friction_fit_r_squared"].value == pytest.approx(whole.r_squared, rel=1e-12)
