"""bench/compare_layers.py: candidate statistics in units of the reference's seed scatter (issue 18)."""

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from compare_layers import compare, fidelity_records, fidelity_scatter, markdown  # noqa: E402
from layer_tables import study_with_layers as _study  # noqa: E402


def test_z_is_the_difference_in_seed_scatters_and_zero_scatter_counts_only_equal_values(tmp_path):
    ref = [_study(tmp_path / "s1", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.57, "window_fill": 1.0, "Sa": 14.0}]),
           _study(tmp_path / "s2", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.59, "window_fill": 1.0, "Sa": 14.0}])]
    cand = _study(tmp_path / "c", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.40, "window_fill": 1.0, "Sa": 15.0},
                                   {"gamma_mJ_m2": 0.0, "phi_mean": 0.42, "window_fill": 1.0, "Sa": 15.0}])
    records = {r["statistic"]: r for r in compare(ref, {"quick": [cand]})}
    phi = records["phi_mean"]
    assert phi["scatter_kind"] == "seeds"
    assert phi["reference_mean"] == pytest.approx(0.58)
    assert phi["scatter"] == pytest.approx(0.02 / math.sqrt(2))
    assert phi["quick_z"] == pytest.approx((0.41 - 0.58) / (0.02 / math.sqrt(2)))
    assert records["window_fill"]["quick_z"] == 0.0  # equal, no scatter: within
    assert math.isnan(records["Sa"]["quick_z"])  # different, no scatter: outside


def test_scatter_from_the_candidate_seeds_for_a_single_reference_layer(tmp_path):
    wide = _study(tmp_path / "w", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.074}])
    medium = _study(tmp_path / "m", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.041}, {"gamma_mJ_m2": 0.5, "phi_mean": 0.053}])
    (phi,) = compare([wide], {"medium": [medium]}, scatter_from_candidate=True)
    assert phi["scatter_kind"] == "candidate seeds" and phi["scatter"] == pytest.approx(0.012 / math.sqrt(2))
    assert phi["medium_z"] == pytest.approx((0.047 - 0.074) / (0.012 / math.sqrt(2)))
    with pytest.raises(SystemExit):
        compare([wide], {"a": [medium], "b": [medium]}, scatter_from_candidate=True)


def test_scatter_from_a_stored_fidelity_record_where_it_has_the_statistic(tmp_path):
    """Two single layers compared in units of a preset's stored seed sd; a statistic the record lacks falls
    back to the strips, an unknown preset is a clear error naming the presets there are."""
    import json

    store = tmp_path / "fidelity.json"
    store.write_text(json.dumps({"presets": {"medium": {"records": [
        {"gamma_mJ_m2": 0.5, "statistic": "phi_mean", "scatter": 0.0075, "scatter_kind": "candidate seeds"}]}}}))
    table = fidelity_scatter("medium", store)
    assert table == {(0.5, "phi_mean"): 0.0075}
    ref = _study(tmp_path / "r", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.074, "Sa": 13.9}])
    (ref / "strips.csv").write_text("strip,phi_mean,Sa\n0,0.05,10\n1,0.09,12\n")  # one layer's strips, no gamma
    cand = _study(tmp_path / "c", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.065, "Sa": 12.9}])
    records = {r["statistic"]: r for r in compare([ref], {"ins": [cand]}, scatter_table=table, scatter_name="medium")}
    assert records["phi_mean"]["scatter_kind"] == "fidelity medium"
    assert records["phi_mean"]["ins_z"] == pytest.approx((0.065 - 0.074) / 0.0075)
    assert records["Sa"]["scatter_kind"] == "strips"
    assert records["Sa"]["ins_z"] == pytest.approx(-1.0 / math.sqrt(2))
    with pytest.raises(SystemExit, match="holds no record of that preset.*medium"):
        fidelity_scatter("quick", store)
    with pytest.raises(SystemExit, match="one source of the scatter"):
        compare([ref], {"ins": [cand]}, scatter_from_candidate=True, scatter_table=table)


def test_pooled_scatter_makes_z_the_two_sample_t_of_two_variants_with_two_seeds_each(tmp_path):
    """Hand-computed: reference 0.074, 0.056 (var 1.62e-4), candidate 0.065, 0.061 (var 8e-6):
    s_p^2 = (1.62e-4 + 8e-6) / 2 = 8.5e-5, standard error sqrt(8.5e-5 (1/2 + 1/2)), t = (0.063 - 0.065) / it."""
    ref = [_study(tmp_path / "r1", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.074}]),
           _study(tmp_path / "r2", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.056}])]
    cand = [_study(tmp_path / "c1", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.065}]),
            _study(tmp_path / "c2", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.061}])]
    (phi,) = compare(ref, {"ins": cand}, pooled=True)
    assert phi["scatter_kind"] == "pooled seeds" and phi["dof"] == 2
    assert phi["scatter"] == pytest.approx(math.sqrt(8.5e-5))
    assert phi["ins_z"] == pytest.approx((0.063 - 0.065) / math.sqrt(8.5e-5))
    assert phi["candidate_values"] == [0.065, 0.061]
    assert "(pooled seeds, 2 dof)" in markdown([phi], ["ins"])
    with pytest.raises(SystemExit, match="2 or more layers of each variant.*1 in the candidate"):
        compare(ref, {"ins": cand[:1]}, pooled=True)
    with pytest.raises(SystemExit, match="exactly one"):
        compare(ref, {"a": cand, "b": cand}, pooled=True)


def test_fidelity_keeps_only_the_gammas_the_preset_has_layers_at(tmp_path):
    sweep = [_study(tmp_path / "s1", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.57}, {"gamma_mJ_m2": 0.1, "phi_mean": 0.4}]),
             _study(tmp_path / "s2", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.59}, {"gamma_mJ_m2": 0.1, "phi_mean": 0.3}])]
    quick = _study(tmp_path / "q", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.40}])
    records = compare(sweep, {"quick": [quick]})
    assert sorted({r["gamma_mJ_m2"] for r in records}) == [0.0, 0.1]
    (phi,) = fidelity_records(records, "quick")
    assert phi["gamma_mJ_m2"] == 0.0 and phi["preset"] == pytest.approx(0.40)
    assert phi["z"] == pytest.approx((0.40 - 0.58) / (0.02 / math.sqrt(2)))


def _strips_without_gamma(study: Path, values: list[float]) -> Path:
    """A strips.csv as one layer's analysis writes it (no gamma column) beside the study's layers.csv."""
    (study / "strips.csv").write_text("strip,phi_mean\n" + "".join(f"{i},{v}\n" for i, v in enumerate(values)))
    return study


def test_a_flat_copy_with_one_layers_strips_takes_the_gamma_of_its_only_layer(tmp_path):
    """A layer's results copied flat (its strips.csv next to a layers.csv of that one layer) serve as a
    reference: the strips take the layer's gamma; with layers of several gammas it is a clear error."""
    ref = _strips_without_gamma(_study(tmp_path / "r", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.07}]), [0.05, 0.09])
    cand = _study(tmp_path / "c", [{"gamma_mJ_m2": 0.5, "phi_mean": 0.08}])
    (phi,) = compare([ref], {"c": [cand]})
    assert phi["scatter_kind"] == "strips" and phi["scatter"] == pytest.approx(0.04 / math.sqrt(2))
    assert phi["c_z"] == pytest.approx(0.01 / (0.04 / math.sqrt(2)))
    two = _strips_without_gamma(_study(tmp_path / "t", [{"gamma_mJ_m2": 0.0, "phi_mean": 0.5},
                                                       {"gamma_mJ_m2": 0.5, "phi_mean": 0.07}]), [0.05])
    with pytest.raises(SystemExit, match="no gamma_mJ_m2 column"):
        compare([two], {"c": [cand]})
