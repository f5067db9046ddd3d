"""Profiles along x and the window-filling share, on layers whose answers are known in closed form."""

import math

import numpy as np
import pytest

from powderbed.analysis.layer import AnalysisOptions, analyze_layer
from powderbed.analysis.profile import bin_edges, filled_fraction, x_profile
from powderbed.io.frame import Box, ParticleFrame

R = 20e-6
GAP = 100e-6
N_Y = 8
W = 2 * R * N_Y


def _cubic_monolayer(n_x=40):
    """Spheres of radius R on a square lattice of spacing 2R resting on z = 0, x in [0, 2R n_x]."""
    i, j = np.meshgrid(np.arange(n_x), np.arange(N_Y), indexing="ij")
    centres = np.column_stack([(2 * i.ravel() + 1) * R, (2 * j.ravel() + 1) * R, np.full(i.size, R)])
    return centres, np.full(i.size, R)


def _cap(h):
    """Volume of a cap of height h of a sphere of radius R."""
    return math.pi * h**2 * (3 * R - h) / 3


def test_square_lattice_monolayer_has_its_closed_form_profile():
    positions, radii = _cubic_monolayer()
    prof = x_profile(positions, radii, (0.24e-3, 1.36e-3), (0.0, W), 0.28e-3, 0.5e-6, GAP)
    np.testing.assert_allclose(prof.x0_m, [0.24e-3, 0.52e-3, 0.8e-3, 1.08e-3], rtol=1e-12)
    # per lattice cell (2R)^2: a hemisphere on a cylinder of height R covers pi R^2
    z_mean = 5 * math.pi * R / 12
    np.testing.assert_allclose(prof.z_mean_m, z_mean, rtol=2e-3)
    np.testing.assert_allclose(prof.coverage, math.pi / 4, rtol=2e-3)
    # P(z_s > R + s) = pi (R^2 - s^2) / 4R^2 = 5 %  ->  s = R sqrt(1 - 0.2 / pi)
    np.testing.assert_allclose(prof.z95_m, R * (1 + math.sqrt(1 - 0.2 / math.pi)), rtol=2e-3)
    # a box up to the gap holds every sphere whole; a box up to z_mean cuts each sphere's top cap
    np.testing.assert_allclose(prof.phi_gap, math.pi * R / (3 * GAP), rtol=1e-9)
    h = prof.z_mean_m
    expected_mean = (4 / 3 * math.pi * R**3 - _cap(2 * R - h)) / (4 * R**2 * h)
    np.testing.assert_allclose(prof.phi_mean, expected_mean, rtol=1e-9)
    assert list(prof.n_particles) == [7 * N_Y] * 4


def test_bins_past_the_end_of_a_layer_are_bare():
    positions, radii = _cubic_monolayer(n_x=20)  # x in [0, 0.8] mm
    prof = x_profile(positions, radii, (0.0, 1.6e-3), (0.0, W), 0.4e-3, 1e-6, GAP)
    assert np.all(prof.coverage[:2] > 0.7) and np.all(prof.coverage[2:] == 0)
    assert np.all(prof.z_mean_m[2:] == 0) and np.all(prof.z95_m[2:] == 0)
    assert np.all(np.isnan(prof.phi_mean[2:])) and np.all(np.abs(prof.phi_gap[2:]) < 1e-12)  # round-off of a touching sphere
    assert list(prof.n_particles) == [10 * N_Y, 10 * N_Y, 0, 0]


def test_bin_edges_cut_the_last_bin_at_the_end():
    np.testing.assert_allclose(bin_edges((0.0, 1.0), 0.3), [0.0, 0.3, 0.6, 0.9, 1.0])
    np.testing.assert_allclose(bin_edges((0.0, 0.9), 0.3), [0.0, 0.3, 0.6, 0.9])
    with pytest.raises(ValueError):
        bin_edges((1.0, 0.0), 0.3)


def test_filled_fraction_is_the_share_of_bins_holding_a_layer():
    z = np.zeros((100, 10))
    z[:30] = 1e-6  # fully covered
    z[30:40, :5] = 1e-6  # half covered
    z[40:50, 0] = 1e-6  # a tenth covered
    assert filled_fraction(z, 1e-6, 10e-6, 0.1) == pytest.approx(0.5)
    assert filled_fraction(z, 1e-6, 10e-6, 0.5) == pytest.approx(0.4)
    assert filled_fraction(z, 1e-6, 10e-6, 0.6) == pytest.approx(0.3)
    assert filled_fraction(np.zeros((10, 3)), 1e-6, 5e-6, 0.1) == 0.0


def test_layer_analysis_flags_a_half_empty_window_and_reports_phi_for_mean_and_gap():
    positions, radii = _cubic_monolayer(n_x=20)  # layer over x in [0, 0.8] mm
    frame = ParticleFrame(positions, radii, Box([0, 0, 0], [1.6e-3, W, 1e-3]))
    opts = AnalysisOptions(window_x_mm=(0.4, 1.2), strip_length_mm=0.4, grid_um=1.0, gap_um=GAP * 1e6)
    assert opts.h_ref == "mean"  # SPEC 4.1 default
    res = analyze_layer(frame, opts)
    g = res.global_metrics
    assert g["window_fill"] == pytest.approx(0.5)
    assert [s["window_fill"] for s in res.strip_metrics] == pytest.approx([1.0, 0.0])
    assert g["phi"] == g["phi_mean"] and g["h_ref_um"] == pytest.approx(g["z_mean_um"])
    # the bare half halves the gap box's content
    assert g["phi_gap"] == pytest.approx(0.5 * math.pi * R / (3 * GAP), rel=1e-9)
    full = res.strip_metrics[0]
    assert full["phi_gap"] == pytest.approx(math.pi * R / (3 * GAP), rel=1e-9)
    by_gap = analyze_layer(frame, opts.model_copy(update={"h_ref": "gap"})).global_metrics
    assert by_gap["phi"] == pytest.approx(g["phi_gap"], rel=1e-12) and by_gap["h_ref_um"] == pytest.approx(100.0)
    assert by_gap["phi_mean"] == pytest.approx(g["phi_mean"], rel=1e-12)


def test_analyze_command_warns_about_a_half_empty_window_and_prints_both_phis(tmp_path):
    from click.testing import CliRunner

    from powderbed.cli import main
    from powderbed.io import write_frame

    positions, radii = _cubic_monolayer(n_x=20)
    write_frame(ParticleFrame(positions, radii, Box([0, 0, 0], [1.6e-3, W, 1e-3], periodic=(False, True, False))),
                tmp_path / "half.h5")
    result = CliRunner().invoke(main, ["analyze", str(tmp_path / "half.h5"), "-o", str(tmp_path / "out"),
                                       "--window-x-mm", "0.4", "1.2", "--strip-length-mm", "0.4", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert "h_ref mean" in result.output and "phi_gap" in result.output
    assert "warning: the layer fills only 50% of the window" in result.output
