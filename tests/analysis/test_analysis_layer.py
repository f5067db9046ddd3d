"""The whole layer analysis (SPEC 4) and the `powderbed analyze` command."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from pydantic import ValidationError

from powderbed.analysis.layer import AnalysisOptions, analyze_layer, read_layer_analysis, write_layer_analysis
from powderbed.analysis.roughness import extra_iso_parameters
from powderbed.cli import main
from powderbed.io import write_frame
from powderbed.io.frame import Box, ParticleFrame

from analysis_cases import random_layer

R = 20e-6


@pytest.fixture(scope="module")
def layer():
    return random_layer(700, 1.4e-3, 0.3e-3, 120e-6, seed=3)


@pytest.fixture(scope="module")
def options():
    return AnalysisOptions(window_x_mm=(0.2, 1.2), strip_length_mm=0.4, grid_um=2.0)


@pytest.fixture(scope="module")
def result(layer, options):
    return analyze_layer(layer, options)


def _cubic_monolayer(n_x=40, n_y=8):
    i, j = np.meshgrid(np.arange(n_x), np.arange(n_y), indexing="ij")
    centres = np.column_stack([(2 * i.ravel() + 1) * R, (2 * j.ravel() + 1) * R, np.full(i.size, R)])
    return ParticleFrame(centres, np.full(i.size, R), Box([0, 0, 0], [2 * R * n_x, 2 * R * n_y, 1e-3]))


@pytest.mark.parametrize("h_ref", ["gap", "max"])
def test_cubic_monolayer_packs_pi_over_6_in_its_own_height(h_ref):
    opts = AnalysisOptions(window_x_mm=(0.24, 1.36), strip_length_mm=0.28, grid_um=1.0, h_ref=h_ref,
                           gap_um=2 * R * 1e6, margin_um=200)
    res = analyze_layer(_cubic_monolayer(), opts)
    # max z_s sits at the grid point nearest a sphere apex, a hair below 2R
    h = res.global_metrics["h_ref_um"] * 1e-6
    assert h == pytest.approx(2 * R, rel=1e-3)
    # a box of height h cuts the cap of height 2R - h off every sphere: phi = (pi/6)(1 - cap/V)(2R/h)
    cap = math.pi * (2 * R - h) ** 2 * (3 * R - (2 * R - h)) / 3
    expected = math.pi / 6 * (1 - cap / (4 / 3 * math.pi * R**3)) * 2 * R / h
    assert res.global_metrics["phi"] == pytest.approx(expected, rel=1e-9)
    np.testing.assert_allclose([(s["x0_mm"], s["x1_mm"]) for s in res.strip_metrics],
                               [(0.24, 0.52), (0.52, 0.8), (0.8, 1.08), (1.08, 1.36)])
    for strip in res.strip_metrics:
        assert strip["phi"] == pytest.approx(expected, rel=1e-9)


def test_mean_height_reference_uses_each_region_mean(result, layer, options):
    res = analyze_layer(layer, options.model_copy(update={"h_ref": "mean"}))
    assert res.global_metrics["h_ref_um"] == pytest.approx(result.global_metrics["z_mean_um"], rel=1e-12)
    for strip, base in zip(res.strip_metrics, result.strip_metrics):
        assert strip["h_ref_um"] == pytest.approx(base["z_mean_um"], rel=1e-12)


def test_extra_iso_parameters_come_from_surfalize_for_each_region(layer):
    opts = AnalysisOptions(window_x_mm=(0.2, 1.0), strip_length_mm=0.4, grid_um=4.0, include_extra_iso=True,
                           extra_iso_parameters=("Sdq", "Sdr"))
    res = analyze_layer(layer, opts)
    hm = res.height_map
    expected = extra_iso_parameters(hm.z * 1e6, hm.dx * 1e6, hm.dy * 1e6, ("Sdq", "Sdr"))
    assert res.global_metrics["Sdq"] == pytest.approx(expected["Sdq"], rel=1e-12)
    assert res.global_metrics["Sdr"] == pytest.approx(expected["Sdr"], rel=1e-12)
    assert all(np.isfinite(s["Sdq"]) for s in res.strip_metrics)


def test_a_bare_strip_has_no_mean_height_box():
    # particles only in the first half of the window: the last strip shows bare substrate
    frame = random_layer(300, 1.0e-3, 0.3e-3, 120e-6, seed=8)
    keep = frame.positions[:, 0] < 0.5e-3
    frame = ParticleFrame(frame.positions[keep], frame.radii[keep], frame.box)
    res = analyze_layer(frame, AnalysisOptions(window_x_mm=(0.1, 0.9), strip_length_mm=0.2, grid_um=4.0,
                                               h_ref="mean"))
    last = res.strip_metrics[-1]
    assert last["h_ref_um"] == 0.0 and math.isnan(last["phi"]) and last["exposed_fraction"] == 1.0
    assert res.strip_metrics[0]["phi"] > 0.3


def test_global_metrics_and_distributions_are_consistent(result):
    g, d = result.global_metrics, result.distributions
    for key in ("phi", "Sa", "Sq", "Ssk", "Sku", "Sp", "Sv", "Sz", "Qk_mean", "Qk_std", "Qk_skew", "Qpk_std",
                "Qk_gauss_sigma", "Qk_tail_slope", "sigma2_zv_um2", "E_Lambda", "lambda_ml", "lambda_fit",
                "n_particles", "n_triangles"):
        assert np.isfinite(g[key]), key
    assert d["Q_k"].shape == d["Q_prime_k"].shape == d["Lambda_k"].shape == (g["n_triangles"],)
    assert d["triangles"].shape == (g["n_triangles"], 3)
    assert g["Qk_std"] == pytest.approx(d["Q_k"].std(), rel=1e-12)
    assert g["E_Lambda"] == pytest.approx(0.5 * d["Lambda_k"].sum(), rel=1e-12)
    assert g["lambda_ml"] == pytest.approx(1 / d["Lambda_k"].mean(), rel=1e-12)
    in_window = d["particle_in_window"]
    assert g["sigma2_zv_um2"] == pytest.approx(d["z_v_m"][in_window].var() * 1e12, rel=1e-9)
    # stacked spheres overlap in projection: the union is smaller than the disc sum
    assert np.all(d["union_area_m2"] <= d["disc_area_sum_m2"] * (1 + 1e-12))
    assert np.abs(d["Q_prime_k"]).sum() < np.abs(d["Q_k"]).sum()
    assert len(result.strip_metrics) == 3
    # the gap boxes of the strips tile the window's gap box (the mean-height boxes differ in height)
    def gap_solid(m, x0, x1):
        return m["phi_gap"] * (x1 - x0) * 0.3 * result.options.gap_um * 1e-3
    assert sum(gap_solid(s, s["x0_mm"], s["x1_mm"]) for s in result.strip_metrics) == pytest.approx(
        gap_solid(g, *result.options.window_x_mm), rel=1e-12)
    assert result.options.h_ref == "mean" and g["phi"] == g["phi_mean"]


def test_written_files_hold_the_parameters_and_the_results(result, tmp_path):
    written = write_layer_analysis(result, tmp_path)
    for name in ("metrics.json", "metrics.csv", "strips.csv", "distributions.npz", "height_map.npz",
                 "figures/height_map.png", "figures/qk_map.png", "figures/qk_pdf.png",
                 "figures/height_histogram.png", "figures/lambda_pdf.png"):
        assert (tmp_path / name).is_file() and written[name] == tmp_path / name
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["options"]["grid_um"] == 2.0 and doc["options"]["window_x_mm"] == [0.2, 1.2]
    assert doc["powderbed_version"] and doc["units"]["Sa"] == "um"
    assert doc["global"]["phi"] == pytest.approx(result.global_metrics["phi"])
    assert len(doc["strips"]) == 3
    with np.load(tmp_path / "distributions.npz") as npz:
        np.testing.assert_array_equal(npz["Q_k"], result.distributions["Q_k"])
    with np.load(tmp_path / "height_map.npz") as npz:
        assert npz["z_m"].shape == result.height_map.z.shape and float(npz["dx_m"]) == pytest.approx(2e-6)
    assert not list(tmp_path.glob(".*.tmp"))
    back = read_layer_analysis(tmp_path)
    assert back.options == result.options
    assert back.strip_metrics[1]["Qk_std"] == pytest.approx(result.strip_metrics[1]["Qk_std"], rel=1e-12)
    np.testing.assert_allclose(back.height_map.z, result.height_map.z, rtol=1e-7)


def _frame_with(layer, positions=None, radii=None, box=None):
    return ParticleFrame(layer.positions if positions is None else positions,
                         layer.radii if radii is None else radii, layer.box if box is None else box)


@pytest.mark.parametrize("case, message", [
    ("nan", "non-finite position"),
    ("outside", "outside the box along z"),
    ("empty", "holds 0 particle centre"),
    ("narrow", "narrower than the largest particle"),
    ("not_periodic", "periodic in y"),
    ("window_outside_box", "is not inside the box"),
])
def test_bad_input_is_named(layer, options, case, message):
    positions = layer.positions.copy()
    frame, opts = layer, options
    if case == "nan":
        positions[5, 0] = np.nan
        frame = _frame_with(layer, positions)
    elif case == "outside":
        positions[7, 2] = 2e-3
        frame = _frame_with(layer, positions)
    elif case == "empty":
        frame = _frame_with(layer, positions[positions[:, 0] > 0.9e-3], layer.radii[positions[:, 0] > 0.9e-3])
        opts = AnalysisOptions(window_x_mm=(0.1, 0.8), strip_length_mm=0.35)
    elif case == "narrow":
        opts = AnalysisOptions(window_x_mm=(0.5, 0.55), strip_length_mm=0.05)
    elif case == "not_periodic":
        frame = _frame_with(layer, box=Box([0, 0, 0], [1.4e-3, 0.3e-3, 1e-3], periodic=[False, False, False]))
    elif case == "window_outside_box":
        opts = AnalysisOptions(window_x_mm=(0.5, 3.0))
    with pytest.raises(ValueError, match=message):
        analyze_layer(frame, opts)


def test_option_validation_names_the_field():
    with pytest.raises(ValidationError, match="window_x_mm"):
        AnalysisOptions(window_x_mm=(2.0, 1.0))
    with pytest.raises(ValidationError, match="strip_length_mm"):
        AnalysisOptions(strip_length_mm=8.0)
    with pytest.raises(ValidationError, match="h_ref"):
        AnalysisOptions(h_ref="top")
    with pytest.raises(ValidationError, match="unknown ISO parameter"):
        AnalysisOptions(extra_iso_parameters=("Sfoo",))


def test_analyze_command_writes_results_and_rejects_bad_windows(layer, tmp_path):
    path = tmp_path / "layer.h5"
    write_frame(layer, path)
    runner = CliRunner()
    out = tmp_path / "analysis"
    result = runner.invoke(main, ["analyze", str(path), "-o", str(out), "--window-x-mm", "0.2", "1.2",
                                  "--strip-length-mm", "0.5", "--grid-um", "2", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert "phi =" in result.output and str(out) in result.output
    doc = json.loads((out / "metrics.json").read_text())
    assert len(doc["strips"]) == 2 and doc["options"]["strip_length_mm"] == 0.5
    bad = runner.invoke(main, ["analyze", str(path), "-o", str(out), "--window-x-mm", "5", "6", "--force"])
    assert bad.exit_code == 2 and "is not inside the box" in bad.output and "Traceback" not in bad.output
    bad = runner.invoke(main, ["analyze", str(path), "-o", str(out), "--grid-um", "-1", "--force"])
    assert bad.exit_code == 2 and "--grid-um" in bad.output


def test_an_unrecognised_file_names_the_format_flag_that_analyze_takes(layer, tmp_path):
    """The reader's message names --from; analyze takes it (and --format) as convert does."""
    path = tmp_path / "layer.h5"
    write_frame(layer, path)
    runner = CliRunner()
    args = ["analyze", str(path), "-o", str(tmp_path / "a"), "--window-x-mm", "0.2", "1.2", "--grid-um", "2",
            "--no-figures"]
    text = tmp_path / "notes.md"
    text.write_text("not particles\n")
    bad = runner.invoke(main, ["analyze", str(text), "-o", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "--from" in bad.output and "Traceback" not in bad.output
    for flag in ("--from", "--format"):
        good = runner.invoke(main, args + [flag, "hdf5", "--force"])
        assert good.exit_code == 0, good.output


def test_analyze_command_takes_window_and_strips_from_the_recorded_spreading_run(layer, tmp_path):
    """Without --window-x-mm the output of a spreading run is analysed as a study does it:
    window (0, 0.7 L) and strips of L / 10 for the run's slice length L (here 1.4 mm)."""
    from powderbed.config import preset
    from powderbed.scenarios.spreading import run_metadata

    scenario = preset("quick").with_updates({"geometry.length_mm": 1.4, "geometry.width_mm": 0.3})
    recorded = ParticleFrame(layer.positions, layer.radii, layer.box, metadata=run_metadata(scenario))
    path = tmp_path / "final.h5"
    write_frame(recorded, path)
    runner = CliRunner()
    out = tmp_path / "a"
    result = runner.invoke(main, ["analyze", str(path), "-o", str(out), "--grid-um", "2", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert "window x = 0-0.98 mm (from the spreading run recorded in the file" in result.output
    doc = json.loads((out / "metrics.json").read_text())
    assert tuple(doc["options"]["window_x_mm"]) == (0.0, 0.98)
    assert doc["options"]["strip_length_mm"] == pytest.approx(0.14)
    # a file without a recorded run gets SPEC's 0-7 mm window, which this 1.4 mm box cannot hold
    path = tmp_path / "plain.h5"
    write_frame(layer, path)
    plain = runner.invoke(main, ["analyze", str(path), "-o", str(tmp_path / "b"), "--no-figures"])
    assert plain.exit_code == 2 and "window x = 0-7 mm (from SPEC defaults" in plain.output
    assert "is not inside the box" in plain.output


def _write_dump_um(frame, path):
    """A LAMMPS dump in micrometres whose header declares no periodicity (as some codes write it)."""
    lo, hi = frame.box.lo * 1e6, frame.box.hi * 1e6
    rows = "\n".join(f"{i + 1} 1 {x:.6f} {y:.6f} {z:.6f} {r:.6f}"
                     for i, ((x, y, z), r) in enumerate(zip(frame.positions * 1e6, frame.radii * 1e6)))
    path.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n"
                    f"{len(frame)}\nITEM: BOX BOUNDS ff ff ff\n"
                    + "".join(f"{a} {b}\n" for a, b in zip(lo, hi))
                    + "ITEM: ATOMS id type x y z radius\n" + rows + "\n")


def test_analyze_command_passes_units_and_box_to_the_reader(layer, tmp_path):
    path = tmp_path / "layer.dump"
    _write_dump_um(layer, path)
    runner = CliRunner()
    args = ["analyze", str(path), "-o", str(tmp_path / "a"), "--window-x-mm", "0.2", "1.2", "--grid-um", "2",
            "--units", "um", "--no-figures"]
    bad = runner.invoke(main, args)
    assert bad.exit_code == 2 and "periodic in y" in bad.output
    box_um = [str(v) for v in (*(layer.box.lo * 1e6), *(layer.box.hi * 1e6))]
    good = runner.invoke(main, args + ["--box", *box_um])
    assert good.exit_code == 0, good.output
    doc = json.loads((tmp_path / "a" / "metrics.json").read_text())
    reference = analyze_layer(layer, AnalysisOptions(window_x_mm=(0.2, 1.2), grid_um=2.0)).global_metrics
    assert doc["global"]["phi"] == pytest.approx(reference["phi"], rel=1e-6)
    assert doc["global"]["Qk_std"] == pytest.approx(reference["Qk_std"], rel=1e-5)
