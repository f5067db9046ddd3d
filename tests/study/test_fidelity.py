"""The report's preset-fidelity section (issue 18): which study is a measured preset, what diverges."""

import math
from pathlib import Path

import pytest

from powderbed.config import preset
from powderbed.study import fidelity
from powderbed.study.config import load_study

RECORDS = [
    {"gamma_mJ_m2": 0.0, "statistic": "phi_mean", "reference_mean": 0.56, "reference_values": [0.55, 0.57],
     "scatter": 0.014, "scatter_kind": "seeds", "preset": 0.33, "z": (0.33 - 0.56) / 0.014},
    {"gamma_mJ_m2": 0.0, "statistic": "Sa", "reference_mean": 15.0, "reference_values": [14.0, 16.0],
     "scatter": 1.4, "scatter_kind": "seeds", "preset": 15.5, "z": 0.5 / 1.4},
    {"gamma_mJ_m2": 0.5, "statistic": "Sku", "reference_mean": 3.6, "reference_values": [3.6],
     "scatter": math.nan, "scatter_kind": "strips", "preset": 3.0, "z": math.nan},
]


@pytest.fixture
def measured(monkeypatch):
    data = {"presets": {"quick": {"summary": "quick vs reference slice", "commands": ["powderbed study x"],
                                  "made_with": "powderbed test", "records": RECORDS}}}
    monkeypatch.setattr(fidelity, "_fidelity", lambda: data)
    return data


def test_the_packaged_quick_study_is_recognised_as_the_quick_preset(measured):
    plan = load_study(None)  # the packaged quick study (make run)
    assert fidelity.matching_preset(plan.base_scenario.to_toml()) == "quick"


def test_a_study_that_changes_the_geometry_is_no_measured_preset(measured):
    wider = preset("quick").with_updates({"geometry.width_mm": 0.5})
    assert fidelity.matching_preset(wider.to_toml()) is None
    assert fidelity.fidelity_html(wider.to_toml()) == ""
    # gamma, seed and output settings do not matter (a study changes them)
    other = preset("quick").with_updates({"seed": 7, "material.surface_energy_mJ_m2": 0.3,
                                          "output.snapshot_interval_s": 0.02})
    assert fidelity.matching_preset(other.to_toml()) == "quick"


def test_the_section_names_every_statistic_outside_the_scatter(measured):
    page = fidelity.fidelity_html(preset("quick").to_toml())
    assert "Fidelity of the quick preset" in page
    assert "Caveat: 2 of 3 statistics" in page and "by more than 2 scatters" in page
    assert "phi_mean at γ = 0" in page and "Sku at γ = 0.5" in page  # no scatter known: not claimed within
    assert "Sa at" not in page
    assert [r["statistic"] for r in fidelity.diverging(measured["presets"]["quick"])] == ["phi_mean", "Sku"]


def test_without_measurements_there_is_no_section(monkeypatch):
    monkeypatch.setattr(fidelity, "_fidelity", lambda: {"presets": {}})
    assert fidelity.fidelity_html(preset("quick").to_toml()) == ""


def test_every_packaged_record_is_found_from_its_own_preset():
    names = list(fidelity._fidelity()["presets"])
    assert {"quick", "medium", "half_width"} <= set(names)
    for name in names:
        assert fidelity.matching_preset(preset(name).to_toml()) == name
        assert f"Fidelity of the {name} preset" in fidelity.fidelity_html(preset(name).to_toml())


def test_the_half_width_studies_of_the_width_convergence_report_the_half_width_record():
    root = Path(__file__).resolve().parents[2]
    for study in ("reference_w050_g05_s1.toml", "insertion/insertion025_w050_g0_s2.toml"):
        plan = load_study(root / "bench" / "studies" / study)
        assert fidelity.matching_preset(plan.base_scenario.to_toml()) == "half_width"
    # a different insertion fraction is another scenario: no record claims it
    plan = load_study(root / "bench" / "studies" / "insertion" / "insertion035_w050_g05_s2.toml")
    assert fidelity.matching_preset(plan.base_scenario.to_toml()) is None
