"""Table I: J1/J2 = 16.8 %; the link's apparent mass at the force sensor."""

import pytest

from coactbench.analysis.inertia import apparent_mass_kg, inertia_comparison
from coactbench.rig import load_rig


def test_table_one_ratio():
    result = inertia_comparison(1693.63, 3.35, 1.20, 50)
    assert result.j1_kg_mm2 == 1693.63
    assert result.j2_kg_mm2 == pytest.approx(1693.63 + 1.20 + 3.35 * 2500)  # 10069.83
    assert result.ratio_percent == pytest.approx(16.8, abs=0.05)


def test_from_the_rig_file():
    inertia = load_rig().config.inertia
    result = inertia_comparison(inertia.link_kg_mm2, inertia.motor_kg_mm2, inertia.gear_kg_mm2, inertia.gear_ratio)
    assert round(result.ratio_percent, 1) == 16.8


def test_apparent_mass_of_the_link():
    # 1693.63 kg·mm² = 1.69363e-3 kg·m², over (0.16 m)²
    assert apparent_mass_kg(1693.63, 0.16) == pytest.approx(1.69363e-3 / 0.0256)
    assert apparent_mass_kg(1693.63, 0.16) == pytest.approx(0.0662, abs=0.00005)


def test_bad_inputs():
    with pytest.raises(ValueError):
        inertia_comparison(0.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        apparent_mass_kg(1.0, 0.0)
