"""The angle-of-repose scenario: the flank fit on constructed profiles, config errors, a tiny run, rolling friction."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from powderbed.analysis.repose import fit_flanks, surface_profile
from powderbed.cli import main
from powderbed.config import ConfigError
from powderbed.scenarios.repose import ReposeConfig, load_repose_config, run_repose

D50 = 37e-6


def _triangle(angle_deg, height=0.4e-3, bin_width=20e-6, length=3e-3):
    x = (np.arange(int(length / bin_width)) + 0.5) * bin_width
    h = np.maximum(0.0, height - np.abs(x - 0.5 * length) * math.tan(math.radians(angle_deg)))
    return x, h


@pytest.mark.parametrize("angle", [10.0, 30.0, 55.0])
def test_a_triangular_heap_gives_its_angle_on_both_flanks(angle):
    fit = fit_flanks(*_triangle(angle))
    assert fit.status == "fitted"
    assert fit.left.angle_deg == pytest.approx(angle, abs=1e-9)
    assert fit.right.angle_deg == pytest.approx(angle, abs=1e-9)
    assert fit.angle_uncertainty_deg < 1e-6 and fit.flank_difference_deg == pytest.approx(0.0, abs=1e-9)
    assert fit.heap_height_m == pytest.approx(0.4e-3, rel=0.05)


def test_a_noisy_30_degree_heap_is_recovered_within_its_uncertainty():
    x, h = _triangle(30.0, bin_width=40e-6)
    rng = np.random.default_rng(3)
    noisy = np.where(h > 0, h + rng.normal(0.0, 0.25 * D50, h.shape), 0.0)
    fit = fit_flanks(x, noisy)
    assert fit.status == "fitted"
    assert 0.3 < fit.angle_uncertainty_deg < 3.0
    assert abs(fit.angle_deg - 30.0) < 3 * fit.angle_uncertainty_deg
    for flank in (fit.left, fit.right):
        assert abs(flank.angle_deg - 30.0) < 3 * flank.angle_uncertainty_deg
        assert flank.n_points >= 8


def test_a_stray_particle_off_the_heap_does_not_enter_the_fit():
    x, h = _triangle(30.0)
    h[5] = 0.1e-3  # a particle lying far left of the heap, below the 80 % line
    fit = fit_flanks(x, h)
    assert fit.left.angle_deg == pytest.approx(30.0, abs=1e-9)


def test_the_profile_is_the_top_of_the_particle_discs():
    positions = np.array([[1.01e-3, 0.0, 0.1e-3]])
    radii = np.array([25e-6])
    x, h = surface_profile(positions, radii, 20e-6, (0.9e-3, 1.1e-3))
    # bin [1.00, 1.02] mm holds the centre: the top of the sphere; [1.02, 1.04] and [0.98, 1.00]: the
    # disc 10 um off centre; the bins beyond are 30 um away, out of reach
    assert h[5] == pytest.approx(0.125e-3)
    assert h[6] == pytest.approx(0.1e-3 + math.sqrt(25e-6**2 - 10e-6**2))
    assert h[4] == pytest.approx(h[6])
    assert h[3] == 0.0 and h[7] == 0.0


def test_a_heap_of_spheres_on_30_degree_slopes_gives_30_degrees():
    r = 18e-6
    centres = [(x, 0.0, z) for z in np.arange(r, 0.5e-3, 2 * r) for x in np.arange(r, 3e-3, 2 * r)
               if z + r <= 0.45e-3 - abs(x - 1.5e-3) * math.tan(math.radians(30.0))]
    positions = np.array(centres)
    x, h = surface_profile(positions, np.full(len(positions), r), 40e-6, (0.0, 3e-3))
    fit = fit_flanks(x, h, min_height=4 * D50)
    assert fit.status == "fitted"
    assert abs(fit.angle_deg - 30.0) < max(1.5, 3 * fit.angle_uncertainty_deg)


def test_a_standing_column_is_too_steep_and_a_layer_is_no_heap():
    x = (np.arange(75) + 0.5) * 40e-6
    column = np.where(np.abs(x - 1.5e-3) < 0.2e-3, 0.6e-3, 0.0)
    fit = fit_flanks(x, column, min_height=4 * D50)
    assert fit.status == "too steep" and math.isnan(fit.angle_deg) and fit.steeper_than_deg > 80.0
    layer = np.full(75, 1.5 * D50)
    fit = fit_flanks(x, layer, min_height=4 * D50)
    assert fit.status == "no heap" and math.isnan(fit.angle_deg) and math.isnan(fit.steeper_than_deg)


@pytest.mark.parametrize("key, value, words", [
    ("material.rolling_friction", -0.1, "greater than or equal to 0"),
    ("fit.flank_range", [0.9, 0.1], "0 <= low < high <= 1"),
    ("phases.max_time_s", 0.05, "ends before the gates stop"),
    ("geometry.column_width_mm", 5.0, "narrower than the substrate"),
    ("sweep.friction", [], "at least one value"),
    ("phases.gate_velocity_mm_s", 0, "greater than 0"),
])
def test_a_bad_value_names_its_key(key, value, words):
    with pytest.raises(ConfigError) as info:
        ReposeConfig().with_updates({key: value})
    assert key in str(info.value) and words in str(info.value)


def test_the_cli_refuses_a_bad_file_and_a_misspelt_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[phases]\nrest_speed_mm_s = -1.0\n")
    result = CliRunner().invoke(main, ["repose", str(bad), "-o", str(tmp_path / "run")])
    assert result.exit_code == 2 and "phases.rest_speed_mm_s" in result.output and "Traceback" not in result.output
    result = CliRunner().invoke(main, ["repose", "-o", str(tmp_path / "run"), "--set", "fit.bin_mm=40"])
    assert result.exit_code == 2 and "did you mean 'bin_um'" in result.output
    assert not (tmp_path / "run").exists()


def test_a_config_file_round_trips(tmp_path):
    cfg = ReposeConfig().with_updates({"material.rolling_friction": 0.2, "seed": 4})
    path = tmp_path / "repose.toml"
    path.write_text(cfg.to_toml())
    assert load_repose_config(path) == cfg


#: a ~170-particle heap of 30-60 um particles (larger dt), released fast: seconds per run
TINY = {"powder.solid_volume_mm3": 0.006, "powder.psd.min_um": 30.0, "powder.psd.max_um": 60.0,
        "geometry.length_mm": 2.0, "geometry.width_mm": 0.15, "geometry.column_width_mm": 0.3,
        "phases.settle_s": 0.012, "phases.gate_velocity_mm_s": 40.0, "phases.gate_travel_mm": 0.9,
        "phases.max_time_s": 0.08, "material.surface_energy_mJ_m2": 0.0, "material.friction": 0.5,
        "numerics.threads": 1, "output.vtk": False}


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The tiny heap without rolling resistance or cohesion (mu = 0.5): low, or none at all."""
    return run_repose(ReposeConfig().with_updates({**TINY, "material.rolling_friction": 0.0}),
                      tmp_path_factory.mktemp("plain") / "run")


def test_a_tiny_run_writes_its_outputs_and_rolling_friction_steepens_the_heap(tmp_path, plain):
    run_dir = tmp_path / "rolling"
    args = ["repose", "-o", str(run_dir), "--set", "material.rolling_friction=0.3"]
    for key, value in TINY.items():
        args += ["--set", f"{key}={json.dumps(value)}"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert "Results in" in result.output
    for name in ("config.toml", "log.csv", "final.h5", "profile.csv", "profile.png", "summary.json"):
        assert (run_dir / name).is_file()
    summary = json.loads((run_dir / "summary.json").read_text())
    for key in ("angle_deg", "angle_uncertainty_deg", "angle_left_deg", "angle_right_deg", "flank_difference_deg",
                "heap_height_mm", "status", "left", "right", "parameters", "seed", "powderbed_version", "at_rest"):
        assert key in summary
    assert summary["parameters"]["rolling_friction"] == 0.3 and summary["seed"] == 1
    assert summary["status"] == "fitted"
    # a finished run is refused without --force
    again = CliRunner().invoke(main, args)
    assert again.exit_code == 2 and "--force" in again.output

    # the same seed without rolling resistance: a lower heap, or none at all
    assert summary["angle_deg"] > 14.0
    if plain["status"] == "fitted":
        assert plain["angle_deg"] < summary["angle_deg"] - 5.0
    else:
        assert plain["status"] == "no heap"
    assert plain["heap_height_mm"] < summary["heap_height_mm"]


def test_cohesion_steepens_the_heap(tmp_path, plain):
    # calibration sweep (docs/calibration.md): mu 0.5, mu_r 0: 3.4 deg at gamma = 0, 15.3 deg at 0.02 mJ/m^2
    cohesive = run_repose(ReposeConfig().with_updates({**TINY, "material.rolling_friction": 0.0,
                                                       "material.surface_energy_mJ_m2": 0.02}), tmp_path / "g")
    # the tiny heap (~170 particles) is chaotic: which side of the 4-median-diameter "no heap"
    # threshold it lands on depends on round-off (CPU, SIMD width). Its height does not: 0.145 vs
    # 0.087 mm here (1.7 x); both were 'no heap' on this machine, 'too steep' on another.
    assert cohesive["heap_height_mm"] > 1.3 * plain["heap_height_mm"]
    if cohesive["status"] == "fitted":
        assert cohesive["angle_deg"] > 10.0
        if plain["status"] == "fitted":
            assert cohesive["angle_deg"] > plain["angle_deg"] + 5.0


def test_a_sweep_writes_its_table_and_figure_and_skips_finished_points(tmp_path):
    from powderbed.scenarios.repose_sweep import FIGURE, TABLE, read_table, run_sweep

    cfg = ReposeConfig().with_updates({**TINY, "sweep.friction": [0.5], "sweep.rolling_friction": [0.2, 0.4],
                                       "sweep.surface_energy_mJ_m2": [0.0]})
    rows = run_sweep(cfg, tmp_path / "sweep")
    table = read_table(tmp_path / "sweep" / TABLE)
    assert [r["rolling_friction"] for r in table] == [0.2, 0.4] and len(rows) == 2
    assert all(r["status"] == "fitted" and r["angle_deg"] > 0.0 for r in table)
    assert (tmp_path / "sweep" / FIGURE).is_file()
    finished = {p: p.stat().st_mtime_ns for p in (tmp_path / "sweep" / "points").glob("*/final.h5")}
    again = run_sweep(cfg, tmp_path / "sweep")
    assert [r["angle_deg"] for r in again] == [r["angle_deg"] for r in rows]
    assert {p: p.stat().st_mtime_ns for p in finished} == finished
    other = cfg.with_updates({"phases.gate_velocity_mm_s": 30.0})
    with pytest.raises(ConfigError, match="another config"):
        run_sweep(other, tmp_path / "sweep")


def test_an_interrupted_run_resumes_to_the_same_heap_bit_for_bit(tmp_path):
    import os
    import signal

    from powderbed.io import read_frame
    from powderbed.scenarios.spreading import RunInterrupted

    cfg = ReposeConfig().with_updates({**TINY, "material.rolling_friction": 0.3})
    full = run_repose(cfg, tmp_path / "full")

    sent = []

    def interrupt_in_the_release(status):  # Ctrl-C once the gates move
        if status["phase"] == "release" and not sent:
            sent.append(status["step"])
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(RunInterrupted):
        run_repose(cfg, tmp_path / "cut", progress=interrupt_in_the_release)
    assert (tmp_path / "cut" / "checkpoint.h5").is_file()
    resumed = run_repose(None, tmp_path / "cut", resume=True)
    assert resumed["steps"] == full["steps"] and resumed["angle_deg"] == full["angle_deg"]
    a, b = read_frame(tmp_path / "full" / "final.h5"), read_frame(tmp_path / "cut" / "final.h5")
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.velocities, b.velocities)
    assert not (tmp_path / "cut" / "checkpoint.h5").exists()
