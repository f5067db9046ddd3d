"""scatter.csv and the report's scatter table: seed and strip standard deviations computed by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from powderbed.study.report import _scatter_html
from powderbed.study.tables import LayerResult, StudyResults, scatter_rows


def _layer(gamma: float, seed: int, phi: float, strips: list[float]) -> LayerResult:
    return LayerResult(name=f"g{gamma}_s{seed}", gamma_mJ_m2=gamma, bond_number=100.0 * gamma, seed=seed, record={},
                       global_metrics={"phi_mean": phi, "Sa": 10.0 + seed},
                       strips=[{"phi_mean": v, "Sa": 10.0} for v in strips], directory=Path("."), swept={})


def _results() -> StudyResults:
    layers = [_layer(0.0, 1, 0.50, [0.4, 0.6]), _layer(0.0, 2, 0.56, [0.5, 0.5, 0.8]), _layer(0.5, 1, 0.1, [0.1])]
    return StudyResults(study_dir=Path("."), study={"reference_diameter_um": 39.0, "layers": []}, layers=layers)


def test_seed_sd_is_the_sample_sd_and_strip_sd_the_mean_over_seeds():
    rows = {(r["gamma_mJ_m2"], r["statistic"]): r for r in scatter_rows(_results())}
    phi = rows[(0.0, "phi_mean")]
    assert phi["n_seeds"] == 2 and phi["seeds"] == "1 2"
    assert phi["mean"] == pytest.approx(0.53)
    assert phi["seed_sd"] == pytest.approx(math.sqrt(2 * 0.03**2))  # ddof = 1
    strip_sds = [math.sqrt(0.02), math.sqrt(((0.1) ** 2 * 2 + 0.2**2) / 2)]  # sample sd of each layer's strips
    assert phi["strip_sd"] == pytest.approx(sum(strip_sds) / 2)
    assert rows[(0.0, "Sa")]["seed_sd"] == pytest.approx(math.sqrt(0.5)) and rows[(0.0, "Sa")]["strip_sd"] == 0.0
    one = rows[(0.5, "phi_mean")]
    assert one["n_seeds"] == 1 and math.isnan(one["seed_sd"]) and math.isnan(one["strip_sd"])  # one strip: no sd
    assert math.isnan(rows[(0.5, "Sku")]["mean"])  # a statistic the layers lack


def test_report_table_shows_only_values_with_several_seeds():
    page = _scatter_html(_results())
    assert "Bo = 0 (γ = 0)" in page and "Bo = 50" not in page
    assert "0.53 ± 0.042" in page
    lone = StudyResults(study_dir=Path("."), study={"reference_diameter_um": 39.0, "layers": []},
                        layers=[_layer(0.0, 1, 0.5, [0.5, 0.5])])
    assert "No Bo of this study has 2 seeds" in _scatter_html(lone)


def _line_results(noise: list[float]) -> StudyResults:
    """phi = 0.6 - 0.001 Bo (+ noise per layer) at Bo = 0, 50, 100, with 2 seeds at Bo = 0 and 100."""
    points = [(0.0, 1), (0.0, 2), (0.5, 1), (1.0, 1), (1.0, 2)]
    layers = [_layer(g, seed, 0.6 - 0.1 * g + e, [0.5]) for (g, seed), e in zip(points, noise)]
    return StudyResults(study_dir=Path("."), study={"reference_diameter_um": 39.0, "layers": []}, layers=layers)


def test_trend_of_an_exact_line_is_its_slope_and_a_perfect_rank_correlation():
    from powderbed.study.tables import trend_rows
    rows = {r["statistic"]: r for r in trend_rows(_line_results([0.0, 0.02, 0.0, 0.0, 0.02]))}
    phi = rows["phi_mean"]
    assert phi["n_layers"] == 5 and (phi["bo_min"], phi["bo_max"]) == (0.0, 100.0)
    assert phi["first"] == pytest.approx(0.61) and phi["last"] == pytest.approx(0.51)
    # the seed pairs differ by 0.02 at both ends: pooled sd = 0.02 / sqrt(2)
    assert phi["pooled_seed_sd"] == pytest.approx(0.02 / math.sqrt(2))
    assert phi["change_in_seed_sd"] == pytest.approx(-0.1 / (0.02 / math.sqrt(2)))
    # least squares through (0, .6), (0, .62), (50, .55), (100, .5), (100, .52): slope -0.001 per Bo
    assert phi["slope_per_100_bo"] == pytest.approx(-0.1, rel=1e-9)
    assert phi["spearman_rho"] < -0.8
    assert math.isnan(rows["Sku"]["slope_per_100_bo"]) and rows["Sku"]["n_layers"] == 0
    # Sa = 10 + seed: no Bo dependence, its rank correlation is 0 by symmetry of the seeds
    assert rows["Sa"]["change"] == pytest.approx(0.0)


def test_rank_correlation_p_value_is_exact_for_few_points():
    from scipy import stats

    from powderbed.study.tables import spearman
    # a perfect order of 3 points: 2 of the 3! pairings reach |rho| = 1
    assert spearman(np.array([0.0, 1.0, 2.0]), np.array([3.0, 2.0, 1.0])) == pytest.approx((-1.0, 1 / 3))
    assert spearman(np.arange(5.0), np.arange(5.0) ** 2) == pytest.approx((1.0, 2 / 120))
    # ties: 2 layers at each end and one between (the worked example's shape), y perfectly ordered
    x, y = np.array([0.0, 0.0, 50.0, 100.0, 100.0]), np.array([0.6, 0.62, 0.55, 0.5, 0.52])
    rho, p = spearman(x, y)
    assert rho == pytest.approx(stats.spearmanr(x, y).statistic)
    assert 0.0 < p < 0.2
    many = np.arange(12.0)
    assert spearman(many, many) == pytest.approx((1.0, stats.spearmanr(many, many).pvalue))  # asymptotic beyond 8


def test_report_lists_the_trends_or_says_why_not():
    from powderbed.study.report import _trends_html
    assert "phi_mean" in _trends_html(_line_results([0.0] * 5)) and "0 → 100" in _trends_html(_line_results([0.0] * 5))
    assert "Fewer than 3 layers" in _trends_html(_results().__class__(study_dir=Path("."), study={}, layers=[
        _layer(0.0, 1, 0.5, [0.5]), _layer(0.5, 1, 0.4, [0.4])]))
