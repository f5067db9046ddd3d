"""scatter.csv and the report's scatter table: seed and strip standard deviations computed by hand."""

from __future__ import annotations

import math
from pathlib import Path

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
