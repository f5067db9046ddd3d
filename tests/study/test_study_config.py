"""The study file: validation errors that name the key, the Bo <-> gamma conversion, the layer plan."""

from __future__ import annotations

import math
import re

import pytest

from powderbed.config import preset
from powderbed.materials import GRAVITY
from powderbed.study.config import StudyConfigError, load_study, parse_study, plan_study, snapshot_interval_s
from powderbed.study.progress import StudyProgress
from powderbed.study.runner import allocate_workers

QUICK_SWEEP = """
[base]
preset = "quick"
[sweep]
surface_energy_mJ_m2 = [0.0, 0.25, 0.5]
"""


def _plan(text: str, tmp_path=None):
    from pathlib import Path

    return plan_study(parse_study(text, "study.toml"), text, "study.toml", Path(tmp_path or "."))


def _error(text: str, tmp_path=None) -> str:
    with pytest.raises(StudyConfigError) as info:
        _plan(text, tmp_path)
    return str(info.value)


def test_packaged_quick_study_is_the_readme_sweep():
    plan = load_study(None)
    assert [layer.gamma_mJ_m2 for layer in plan.layers] == [0.0, 0.25, 0.5]
    assert len({layer.seed for layer in plan.layers}) == 1
    # the quick preset, with the study's coarse snapshots (end time / 15, no .vtu) for the layer-formation figures
    snapshots = {"output.snapshot_interval_s": snapshot_interval_s(preset("quick")), "output.snapshot_vtk": False}
    assert plan.base_scenario == preset("quick").with_updates(snapshots)
    # every layer is that with only gamma and seed changed
    for layer in plan.layers:
        assert layer.scenario == preset("quick").with_updates(
            {**snapshots, "material.surface_energy_mJ_m2": layer.gamma_mJ_m2, "seed": layer.seed})


def test_bond_number_uses_the_untruncated_number_mean_by_default():
    # SPEC 1: with d_ref = exp(mu + sigma^2/2) ~ 39.1 um, gamma = 0.05 mJ/m2 gives Bo ~ 27.2, 0.5 gives ~ 272
    plan = _plan(QUICK_SWEEP.replace("[0.0, 0.25, 0.5]", "[0.05, 0.5]"))
    assert plan.reference_diameter_m == pytest.approx(39.08e-6, rel=1e-3)
    assert [round(layer.bond_number, 1) for layer in plan.layers] == [27.1, 271.2]


def test_bond_numbers_convert_to_surface_energies_with_d_ref():
    plan = _plan("""
[base]
preset = "quick"
[sweep]
bond_numbers = [0.0, 100.0]
reference_diameter_um = 37.0
""")
    rho = plan.base_scenario.material.density_kg_m3
    gamma = 100.0 * rho * (37e-6) ** 2 * GRAVITY / 36.0  # J/m2
    assert plan.reference_diameter_m == 37e-6
    assert [layer.gamma_mJ_m2 for layer in plan.layers] == pytest.approx([0.0, gamma * 1e3], rel=1e-12)
    assert [layer.bond_number for layer in plan.layers] == pytest.approx([0.0, 100.0], rel=1e-12)


def test_repetitions_give_consecutive_seeds_for_every_value():
    plan = _plan(QUICK_SWEEP + "repetitions = 2\n")
    assert [(layer.gamma_mJ_m2, layer.seed) for layer in plan.layers] == [
        (0.0, 1), (0.0, 2), (0.25, 1), (0.25, 2), (0.5, 1), (0.5, 2)]
    assert len({layer.name for layer in plan.layers}) == 6
    assert len({layer.simulation_hash for layer in plan.layers}) == 6


def test_more_seeds_run_only_at_the_values_named():
    plan = _plan(QUICK_SWEEP + "seeds = [1]\nmore_seeds = { at = [0.0, 0.5], seeds = [2, 3] }\n")
    assert [(layer.gamma_mJ_m2, layer.seed) for layer in plan.layers] == [
        (0.0, 1), (0.0, 2), (0.0, 3), (0.25, 1), (0.5, 1), (0.5, 2), (0.5, 3)]
    assert len({layer.name for layer in plan.layers}) == 7
    # with Bond numbers, `at` is in Bo
    bonds = _plan("[base]\npreset = \"quick\"\n[sweep]\nbond_numbers = [0.0, 100.0]\n"
                  "more_seeds = { at = [100.0], seeds = [5] }\n")
    assert [(round(layer.bond_number), layer.seed) for layer in bonds.layers] == [(0, 1), (100, 1), (100, 5)]


def test_default_analysis_follows_the_scenario():
    quick = _plan(QUICK_SWEEP)
    length = quick.base_scenario.geometry.length_mm
    assert quick.analysis_options.window_x_mm == pytest.approx((0.0, 0.7 * length))
    assert quick.analysis_options.strip_length_mm == pytest.approx(0.1 * length)
    assert len(quick.analysis_options.strips_mm()) == 7
    assert quick.analysis_options.gap_um == quick.base_scenario.geometry.gap_um
    reference = _plan(QUICK_SWEEP.replace('"quick"', '"reference"'))
    assert reference.analysis_options.window_x_mm == (0.0, 7.0)  # SPEC 3
    assert reference.analysis_options.strip_length_mm == 1.0  # SPEC 4
    explicit = _plan(QUICK_SWEEP + "[analysis]\nwindow_x_mm = [0.5, 2.5]\ngrid_um = 2.0\n")
    assert explicit.analysis_options.window_x_mm == (0.5, 2.5)
    assert explicit.analysis_options.grid_um == 2.0


def test_base_config_path_is_relative_to_the_study_file(tmp_path):
    (tmp_path / "run.toml").write_text(preset("quick").with_updates({"geometry.gap_um": 120.0}).to_toml())
    study = tmp_path / "study.toml"
    study.write_text('[base]\nconfig = "run.toml"\n[sweep]\nsurface_energy_mJ_m2 = [0.1]\n')
    plan = load_study(study)
    assert plan.layers[0].scenario.geometry.gap_um == 120.0
    assert plan.analysis_options.gap_um == 120.0


@pytest.mark.parametrize("text, named", [
    (QUICK_SWEEP + "workerz = 2\n", "unknown key 'sweep.workerz'"),
    (QUICK_SWEEP.replace('preset = "quick"', 'preset = "quick"\nconfig = "a.toml"'), "exactly one of base.preset"),
    (QUICK_SWEEP + "bond_numbers = [1.0]\n", "exactly one of sweep.surface_energy_mJ_m2"),
    (QUICK_SWEEP.replace("0.25", "-0.25"), "sweep.surface_energy_mJ_m2 must hold finite values >= 0"),
    (QUICK_SWEEP.replace("0.25", "0.5"), "lists a value twice"),
    (QUICK_SWEEP + "seeds = [1]\nrepetitions = 2\n", "at most one of sweep.seeds"),
    (QUICK_SWEEP + "seeds = []\n", "sweep.seeds is empty"),
    (QUICK_SWEEP + "[execution]\nworkers = 0\n", "execution.workers"),
    (QUICK_SWEEP + "[base.overrides]\nseed = 4\n", "must not set 'seed'"),
    ("[sweep]\nsurface_energy_mJ_m2 = [0.1]\n", "'base': Field required"),
    (QUICK_SWEEP + "[analysis]\ngrid_mm = 1.0\n", "analysis.grid_mm"),
    (QUICK_SWEEP + "[analysis]\nstrip_length_mm = -1.0\n", "analysis.strip_length_mm"),
    (QUICK_SWEEP.replace('"quick"', '"quik"'), "base.preset: unknown preset 'quik'"),
    ('[base]\nconfig = "missing.toml"\n[sweep]\nsurface_energy_mJ_m2 = [0.1]\n', "base.config"),
    (QUICK_SWEEP + '[base.overrides]\n"geometry.gap_um" = -5.0\n', "base.overrides"),
    ("[base\n", "not valid TOML"),
    (QUICK_SWEEP + "more_seeds = { at = [0.3], seeds = [2] }\n", "sweep.more_seeds.at lists [0.3]"),
    (QUICK_SWEEP + "seeds = [1, 2]\nmore_seeds = { at = [0.5], seeds = [2] }\n", "more_seeds.seeds repeats [2]"),
    (QUICK_SWEEP + "more_seeds = { at = [0.5], seeds = [1] }\n", "more_seeds.seeds repeats [1]"),
    (QUICK_SWEEP + "more_seeds = { at = [], seeds = [2] }\n", "sweep.more_seeds needs a non-empty 'at'"),
    (QUICK_SWEEP + "more_seeds = { at = [0.5] }\n", "sweep.more_seeds.seeds"),
])
def test_bad_study_files_name_the_key(text, named):
    message = _error(text)
    assert message.startswith("study.toml: ")
    assert named in message
    assert "Traceback" not in message


def test_a_missing_study_file_is_one_clear_error(tmp_path):
    with pytest.raises(StudyConfigError, match="does not exist"):
        load_study(tmp_path / "nope.toml")


@pytest.mark.parametrize("layers, cores, workers, threads, expected", [
    (3, 2, None, None, (2, 1)),     # two layers at once, one thread each
    (1, 2, None, None, (1, 2)),     # a single layer gets both cores
    (11, 16, None, 4, (4, 4)),      # threads fixed: as many workers as fit
    (11, 16, 3, None, (3, 5)),      # workers fixed: cores shared among them
    (2, 16, 8, None, (2, 8)),       # never more workers than layers
])
def test_workers_times_threads_fit_the_cores(layers, cores, workers, threads, expected):
    assert allocate_workers(layers, cores, workers, threads) == expected


def test_study_eta_adds_waiting_layers_at_the_mean_duration_over_the_workers():
    view = StudyProgress("t", workers=2, threads=1)
    for name in "abcd":
        view.add(name, 0.0, 0.0, 1)
    view.start("a", "simulating")
    view.start("b", "simulating")
    view.layers["a"].started_at -= 100.0   # a: 100 s in, 50 s to go -> 150 s per layer
    view.layers["b"].started_at -= 100.0
    view.update("a", {"eta_s": 50.0, "time_s": 0.2, "end_time_s": 0.4})
    view.update("b", {"eta_s": 50.0})
    assert view.counts() == {"done": 0, "running": 2, "waiting": 2, "failed": 0, "interrupted": 0}
    # 50 s for the running ones, then two layers of 150 s on two workers
    assert view.study_eta_s() == pytest.approx(50.0 + 2 * 150.0 / 2, rel=1e-3)
    view.finish("a", "done", wall_s=150.0)
    assert view.counts()["done"] == 1
    assert math.isfinite(view.study_eta_s())


def test_status_line_names_each_running_layer_with_its_simulated_time_and_eta():
    view = StudyProgress("t", workers=2, threads=1)
    for name in ("g0.5_s1", "g0.5_s2", "g0_s1"):
        view.add(name, 0.0, 0.0, 1)
    view.start("g0.5_s1", "simulating")
    view.update("g0.5_s1", {"phase": "spreading", "time_s": 0.5401, "end_time_s": 1.5, "eta_s": 3725.0})
    line = view.status_line()
    assert re.fullmatch(r"\d\d:\d\d:\d\d 0 done, 1 running, 2 waiting \| g0.5_s1 spreading t = 0.540/1.5 s "
                        r"ETA 1h02m \| study ETA .+", line), line
    view.finish("g0.5_s1", "interrupted")
    assert "1 interrupted" in view.status_line() and "g0.5_s1" not in view.status_line()


def test_study_command_needs_exactly_one_of_a_file_or_quick(tmp_path):
    from click.testing import CliRunner

    from powderbed.cli import main

    neither = CliRunner().invoke(main, ["study", "-o", str(tmp_path / "out")])
    assert neither.exit_code == 2 and "give either a STUDY_FILE or --quick" in neither.output
    missing = CliRunner().invoke(main, ["study", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "out")])
    assert missing.exit_code == 2 and "does not exist" in missing.output  # a bad input, as for simulate
    assert not (tmp_path / "out").exists()  # nothing was written


def test_the_worked_example_study_file_plans_the_whole_sweep_with_seed_scatter():
    from pathlib import Path
    study = Path(__file__).resolve().parents[2] / "examples" / "medium_study" / "study.toml"
    plan = load_study(study)
    assert plan.base_scenario.geometry.width_mm == 0.25 and plan.base_scenario.geometry.length_mm == 10.0
    gammas = sorted({layer.gamma_mJ_m2 for layer in plan.layers})
    assert gammas == pytest.approx([0.05 * k for k in range(11)])
    two_seeds = sorted(g for g in gammas if sum(layer.gamma_mJ_m2 == g for layer in plan.layers) == 2)
    assert two_seeds == pytest.approx([0.0, 0.25, 0.5]) and len(plan.layers) == 14
