"""A study that sweeps other scenario keys besides gamma (sweep.keys): validation, the grid, names, outputs.

The end-to-end part runs one miniature study of two layers (material.rolling_friction = 0 and 0.2 at
gamma = 0, seed 1), shared by the tests of this module.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from rich.console import Console

from powderbed.study.config import StudyConfigError, load_study, parse_study, plan_study
from powderbed.study.report import build_report
from powderbed.study.runner import run_study, write_study_record

from miniature_study import miniature_study

BASE = """
[base]
preset = "quick"
[sweep]
surface_energy_mJ_m2 = [0.0, 0.2]
seeds = [1, 2]
"""
ROLLING = '[sweep.keys]\n"material.rolling_friction" = [0.0, 0.1, 0.3]\n'
KEY = "material.rolling_friction"


def _plan(text: str):
    return plan_study(parse_study(text, "study.toml"), text, "study.toml", Path("."))


def _error(text: str) -> str:
    with pytest.raises(StudyConfigError) as info:
        _plan(text)
    return str(info.value)


@pytest.mark.parametrize("keys, named", [
    ('"material.rolling_frictoin" = [0.1]',
     "'material.rolling_frictoin' is not a scenario key (did you mean 'material.rolling_friction'?)"),
    ('"material" = [0.1]', "'material' is not a scenario key"),
    ('"material.rolling_friction" = [0.1, -1.0]',
     "sweep.keys: material.rolling_friction = -1.0 is not a valid value: 'material.rolling_friction': "
     "Input should be greater than or equal to 0"),
    ('"material.rolling_friction" = ["high"]', "material.rolling_friction = 'high' is not a valid value"),
    ('"geometry.gap_um" = [100.0, 10.0]', "geometry.gap_um = 10.0 is not a valid value"),
    ('"material.rolling_friction" = [0.1, 0.3, 0.1]', "'material.rolling_friction' lists a value twice (0.1)"),
    ('"material.rolling_friction" = [0, 0.0]', "lists a value twice"),
    ('"material.rolling_friction" = []', "'material.rolling_friction' lists no values"),
    ('"material.surface_energy_mJ_m2" = [0.1]', "must not sweep 'material.surface_energy_mJ_m2'"),
    ('"seed" = [3]', "must not sweep 'seed'"),
    ('"numerics.threads" = [1, 2]', "must not sweep 'numerics.threads'"),
])
def test_bad_swept_keys_name_the_key_and_the_value(keys, named):
    message = _error(BASE + "[sweep.keys]\n" + keys + "\n")
    assert message.startswith("study.toml: ")
    assert named in message
    assert "Traceback" not in message


def test_a_swept_key_must_not_also_be_a_base_override():
    message = _error(BASE + ROLLING + '[base.overrides]\n"material.rolling_friction" = 0.5\n')
    assert "'material.rolling_friction' is in base.overrides and in sweep.keys" in message


def test_the_grid_is_gamma_times_every_keys_values_times_seeds():
    plan = _plan(BASE + ROLLING + '"material.friction" = [0.1, 0.5]\n')
    assert len(plan.layers) == 2 * 3 * 2 * 2
    # gamma ascending, then the keys' values in the file's order (the last key fastest), then seed
    assert [layer.name for layer in plan.layers[:5]] == [
        "g0_mur0_mu0.1_s1", "g0_mur0_mu0.1_s2", "g0_mur0_mu0.5_s1", "g0_mur0_mu0.5_s2", "g0_mur0.1_mu0.1_s1"]
    assert plan.layers[-1].name == "g0.2_mur0.3_mu0.5_s2"
    assert len({layer.name for layer in plan.layers}) == len(plan.layers)
    assert len({layer.simulation_hash for layer in plan.layers}) == len(plan.layers)
    for layer in plan.layers:
        assert layer.scenario.material.rolling_friction == layer.swept[KEY]
        assert layer.scenario.material.friction == layer.swept["material.friction"]
        assert layer.scenario.material.surface_energy_mJ_m2 == layer.gamma_mJ_m2
    assert plan.swept_keys == {KEY: [0.0, 0.1, 0.3], "material.friction": [0.1, 0.5]}


def test_a_study_without_swept_keys_keeps_its_layer_names_and_hashes():
    plain = _plan(BASE)
    assert [layer.name for layer in plain.layers] == ["g0_s1", "g0_s2", "g0.2_s1", "g0.2_s2"]
    assert all(layer.swept == {} for layer in plain.layers)
    assert plain.swept_keys == {}
    # sweeping a key at the base scenario's value alone changes the names, not the simulations
    single = _plan(BASE + '[sweep.keys]\n"material.rolling_friction" = [0.0]\n')
    assert [layer.name for layer in single.layers] == ["g0_mur0_s1", "g0_mur0_s2", "g0.2_mur0_s1", "g0.2_mur0_s2"]
    assert [layer.simulation_hash for layer in single.layers] == [layer.simulation_hash for layer in plain.layers]


def test_only_another_key_can_be_swept_at_one_gamma():
    plan = _plan(BASE.replace("[0.0, 0.2]", "[0.1]").replace("[1, 2]", "[1]") + ROLLING)
    assert [layer.name for layer in plan.layers] == ["g0.1_mur0_s1", "g0.1_mur0.1_s1", "g0.1_mur0.3_s1"]
    assert {layer.bond_number for layer in plan.layers} == {plan.layers[0].bond_number}


def test_keys_without_a_tag_use_their_last_part_and_lists_read_as_names():
    plan = _plan(BASE + '[sweep.keys]\n"geometry.blade_start_x_mm" = [0.0, 0.05]\n'
                 '"powder.region_x_mm" = [[0.3, 0.8], [0.25, 0.75]]\n')
    assert plan.layers[0].name == "g0_blade-start-x-mm0_region-x-mm0.3-0.8_s1"
    assert plan.layers[3].scenario.powder.region_x_mm == (0.25, 0.75)


def test_study_json_lists_the_swept_keys_only_when_there_are_some(tmp_path):
    write_study_record(_plan(BASE), tmp_path / "plain")
    plain = json.loads((tmp_path / "plain" / "study.json").read_text())
    assert "swept_keys" not in plain and all("swept" not in entry for entry in plain["layers"])
    write_study_record(_plan(BASE + ROLLING), tmp_path / "swept")
    swept = json.loads((tmp_path / "swept" / "study.json").read_text())
    assert swept["swept_keys"] == [{"key": KEY, "tag": "mur", "values": [0.0, 0.1, 0.3]}]
    assert swept["layers"][2] == {"name": "g0_mur0.1_s1", "gamma_mJ_m2": 0.0, "bond_number": 0.0, "seed": 1,
                                  "swept": {KEY: 0.1}}


# ---- one miniature study of two layers, rolling friction 0 and 0.2 ---------------------------------------
ROLLING_VALUES = (0.0, 0.2)
MINI = miniature_study("rolling friction sweep", (0.0,),
                       extra_sections=f'[sweep.keys]\n"{KEY}" = [{", ".join(map(str, ROLLING_VALUES))}]\n')


@pytest.fixture(scope="module")
def swept_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("swept_study")
    (root / "mini.toml").write_text(MINI)
    out = root / "out"
    quiet = Console(file=io.StringIO())
    first = run_study(load_study(root / "mini.toml"), out, workers=2, threads=1, console=quiet)
    report = build_report(out)
    again = run_study(load_study(root / "mini.toml"), out, workers=2, threads=1, console=quiet)
    return {"out": out, "first": first, "again": again, "report": report}


def _rows(path: Path) -> list[dict]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_each_value_of_the_swept_key_is_one_layer_and_a_rerun_skips_them(swept_study):
    names = ["g0_mur0_s1", "g0_mur0.2_s1"]
    assert set(swept_study["first"]["ran"]) == set(names)
    assert set(swept_study["again"]["skipped"]) == set(names) and swept_study["again"]["ran"] == []
    for name, value in zip(names, ROLLING_VALUES):
        layer = swept_study["out"] / "layers" / name
        assert json.loads((layer / "layer.json").read_text())["swept"] == {KEY: value}
        assert f"rolling_friction = {value}" in (layer / "config.toml").read_text()


def test_layer_and_strip_tables_have_a_column_of_the_swept_key(swept_study):
    out = swept_study["out"]
    layers = _rows(out / "layers.csv")
    assert [row["layer"] for row in layers] == ["g0_mur0_s1", "g0_mur0.2_s1"]
    assert [float(row[KEY]) for row in layers] == list(ROLLING_VALUES)
    assert list(layers[0])[:6] == ["layer", "gamma_mJ_m2", "bond_number", "d_ref_um", "seed", KEY]
    strips = _rows(out / "strips.csv")
    assert sorted({float(row[KEY]) for row in strips}) == list(ROLLING_VALUES)
    assert all(row[KEY] for row in strips)


def test_report_and_figures_name_the_swept_key_and_its_values(swept_study):
    page = swept_study["report"].read_text()
    assert "Swept scenario keys" in page and f"<code>{KEY}</code> = 0, 0.2" in page
    assert "<code>mur</code>" in page
    assert f"<th>{KEY}</th>" in page  # the summary table's column
    legend = (swept_study["out"] / "figures" / "phi_vs_bo.svg").read_text()
    for value in ("0", "0.2"):
        assert f"global (window), {KEY} = {value}" in legend
    assert f"{KEY} = 0.2" in (swept_study["out"] / "figures" / "qk_pdfs.svg").read_text()
