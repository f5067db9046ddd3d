"""bench/compare_engines.py --studies: two engines' layers in units of their pooled seed scatter (issue 16)."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from compare_engines import METRICS, compare_studies  # noqa: E402
from layer_tables import study_with_layers as _study  # noqa: E402


def test_difference_is_in_units_of_the_pooled_seed_sd_at_the_common_gammas(tmp_path):
    native = _study(tmp_path / "native", [
        {"gamma_mJ_m2": 0.0, "seed": 1, "phi_mean": 0.57, "Sa": 14.0},
        {"gamma_mJ_m2": 0.0, "seed": 2, "phi_mean": 0.59, "Sa": 14.0},
        {"gamma_mJ_m2": 0.25, "seed": 1, "phi_mean": 0.30, "Sa": 12.0}])
    lammps = _study(tmp_path / "lammps", [
        {"gamma_mJ_m2": 0.0, "seed": 1, "phi_mean": 0.60, "Sa": 14.0},
        {"gamma_mJ_m2": 0.0, "seed": 2, "phi_mean": 0.64, "Sa": 14.0}])
    records = {r["statistic"]: r for r in compare_studies(native, lammps)}
    assert set(records) == set(METRICS) and all(r["gamma_mJ_m2"] == 0.0 for r in records.values())
    phi = records["phi_mean"]
    sd_n, sd_l = 0.02 / math.sqrt(2), 0.04 / math.sqrt(2)
    assert (phi["native_mean"], phi["lammps_mean"]) == pytest.approx((0.58, 0.62))
    assert phi["pooled_seed_sd"] == pytest.approx(math.sqrt((sd_n**2 + sd_l**2) / 2))
    assert phi["z"] == pytest.approx(0.04 / phi["pooled_seed_sd"])
    assert records["Sa"]["z"] == 0.0  # equal, no scatter
    assert records["Sq"]["native_seeds"] == 0 and math.isnan(records["Sq"]["z"])  # a column neither has


def test_a_single_seed_on_one_side_uses_the_other_sides_sd(tmp_path):
    native = _study(tmp_path / "native", [{"gamma_mJ_m2": 0.5, "seed": 1, "phi_mean": 0.05},
                                          {"gamma_mJ_m2": 0.5, "seed": 2, "phi_mean": 0.07}])
    lammps = _study(tmp_path / "lammps", [{"gamma_mJ_m2": 0.5, "seed": 1, "phi_mean": 0.04}])
    phi = {r["statistic"]: r for r in compare_studies(native, lammps)}["phi_mean"]
    assert math.isnan(phi["lammps_sd"]) and phi["pooled_seed_sd"] == pytest.approx(0.02 / math.sqrt(2))
    assert phi["z"] == pytest.approx(-0.02 / phi["pooled_seed_sd"])


def test_studies_without_a_common_gamma_are_refused(tmp_path):
    native = _study(tmp_path / "native", [{"gamma_mJ_m2": 0.0, "seed": 1, "phi_mean": 0.57}])
    lammps = _study(tmp_path / "lammps", [{"gamma_mJ_m2": 0.5, "seed": 1, "phi_mean": 0.05}])
    with pytest.raises(SystemExit, match="no gamma in common"):
        compare_studies(native, lammps)


def test_several_studies_of_one_engine_are_pooled(tmp_path):
    first = _study(tmp_path / "n1", [{"gamma_mJ_m2": 0.0, "seed": 1, "phi_mean": 0.54},
                                     {"gamma_mJ_m2": 0.0, "seed": 2, "phi_mean": 0.57}])
    second = _study(tmp_path / "n2", [{"gamma_mJ_m2": 0.0, "seed": 1, "phi_mean": 0.573},
                                      {"gamma_mJ_m2": 0.0, "seed": 2, "phi_mean": 0.591}])
    lammps = _study(tmp_path / "lammps", [{"gamma_mJ_m2": 0.0, "seed": 1, "phi_mean": 0.60}])
    phi = {r["statistic"]: r for r in compare_studies([first, second], lammps)}["phi_mean"]
    values = [0.54, 0.57, 0.573, 0.591]
    assert phi["native_seeds"] == 4 and phi["native_mean"] == pytest.approx(sum(values) / 4)
    mean = sum(values) / 4
    assert phi["native_sd"] == pytest.approx(math.sqrt(sum((v - mean) ** 2 for v in values) / 3))
