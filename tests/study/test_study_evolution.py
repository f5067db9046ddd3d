"""A study records how each layer formed: snapshots by default, profiles along x over time, the mass
balance in layers.csv and the report, phi for h_ref = mean and gap side by side, window filling."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from powderbed.config import preset
from powderbed.scenarios.mass_balance import CATEGORIES
from powderbed.study.config import STUDY_SNAPSHOTS, load_study, parse_study, plan_study, snapshot_interval_s
from powderbed.study.evolution import read_mass_balance, read_profiles
from powderbed.study.report import build_report
from powderbed.study.runner import run_study

from miniature_study import miniature_study


def test_a_study_snapshots_every_layer_coarsely_without_vtu_unless_its_scenario_chose():
    plan = load_study(None)  # the packaged quick study
    out = plan.base_scenario.output
    assert out.snapshot_interval_s == pytest.approx(preset("quick").phases.end_time_s / STUDY_SNAPSHOTS)
    assert not out.snapshot_vtk and out.vtk  # final.vtu stays
    assert snapshot_interval_s(preset("reference")) == pytest.approx(0.1)
    text = miniature_study("own snapshots", (0.0,), extra_overrides='"output.snapshot_interval_s" = 0.01\n')
    chosen = plan_study(parse_study(text), text, "own.toml", base_dir=Path("."))
    assert chosen.base_scenario.output.snapshot_interval_s == 0.01 and chosen.base_scenario.output.snapshot_vtk


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    root = tmp_path_factory.mktemp("evolution")
    study_file = root / "mini.toml"
    study_file.write_text(miniature_study("evolution", (0.0,)))
    out = root / "out"
    run_study(load_study(study_file), out, workers=1, threads=1)
    build_report(out)
    return out


def test_layers_table_holds_the_final_mass_balance_and_both_packing_fractions(finished):
    with (finished / "layers.csv").open() as f:
        row, = list(csv.DictReader(f))
    summary = json.loads((finished / "layers" / row["layer"] / "summary.json").read_text())
    counts = [int(float(row[f"powder_{c}_count"])) for c in CATEGORIES]
    assert sum(counts) == summary["n_particles_initial"]
    assert sum(float(row[f"powder_{c}_volume_mm3"]) for c in CATEGORIES) == pytest.approx(
        summary["psd_sample"]["solid_volume_mm3"], rel=1e-9)
    assert int(float(row["powder_layer_count"])) > 0
    phi_mean, phi_gap = float(row["phi_mean"]), float(row["phi_gap"])
    assert float(row["phi"]) == phi_mean and 0 < phi_gap < 0.75 and 0 < phi_mean < 0.75
    assert 0.0 <= float(row["window_fill"]) <= 1.0


def test_profiles_follow_the_snapshots_to_the_final_state(finished):
    layer = finished / "layers" / "g0_s1"
    snapshots = sorted((layer / "snapshots").glob("snapshot_*.h5"))
    # t = 0 and every end time / 15 (the last one may fall a step past the end, as steps are whole)
    assert len(snapshots) in (STUDY_SNAPSHOTS, STUDY_SNAPSHOTS + 1) and not list((layer / "snapshots").glob("*.vtu"))
    prof = read_profiles(layer / "analysis")
    times = prof["time_s"]
    assert times[0] == 0.0 and times[-1] == pytest.approx(0.03, abs=1e-6) and np.all(np.diff(times) > 0)
    assert len(times) == STUDY_SNAPSHOTS + 1  # the snapshots, then the final state unless it repeats the last
    assert prof["z_mean_m"].shape == (len(times), len(prof["x0_m"]))
    # at t = 0 the powder sits in its region [0.1, 0.45] mm only
    x_mid = 0.5 * (prof["x0_m"] + prof["x1_m"])
    first = prof["coverage"][0]
    assert np.all(first[(x_mid < 0.08e-3) | (x_mid > 0.5e-3)] == 0) and first[(x_mid > 0.15e-3) & (x_mid < 0.4e-3)].min() > 0
    # every particle is in one profile bin, or off the substrate
    assert prof["n_particles"][0].sum() == json.loads((layer / "summary.json").read_text())["n_particles_initial"]


def test_report_shows_the_mass_balance_profiles_and_window_filling(finished):
    balance = read_mass_balance(finished / "layers" / "g0_s1")
    total = sum(balance[f"{c}_count"] for c in CATEGORIES)
    assert np.all(total == total[0])
    page = (finished / "report.html").read_text()
    for name in ("mass_balance", "layer_profiles", "phi_vs_bo"):
        assert f'data-figure="{name}"' in page and (finished / "figures" / f"{name}.png").is_file()
    assert "Window filling" in page and "phi_gap" in page and "powder_layer_count" in page


def test_report_lists_the_layers_whose_window_is_partly_bare():
    from powderbed.study.report import _window_warnings
    from powderbed.study.tables import LayerResult, StudyResults

    def layer(name, fill, strips):
        return LayerResult(name, 0.5, 271.0, 1, {}, {"window_fill": fill}, strips, Path("."))

    half = layer("g0.5_s1", 0.57, [{"x0_mm": 0.0, "x1_mm": 1.0, "window_fill": 1.0},
                                   {"x0_mm": 4.0, "x1_mm": 5.0, "window_fill": 0.0}])
    text = _window_warnings(StudyResults(Path("."), {}, [half, layer("g0_s1", 1.0, []),
                                                         layer("old", float("nan"), [])]))
    assert "g0.5_s1" in text and "57%" in text and "x = 4-5 mm" in text
    assert "g0_s1 " not in text and "Not computed" in text and "old" in text
    assert "Every analysed layer fills" in _window_warnings(StudyResults(Path("."), {}, [layer("g0_s1", 1.0, [])]))
