"""A study on the LAMMPS engine: [execution] engine and ranks, and a miniature two-layer study run end to end.

The miniature study (the tiny layers of test_study_end_to_end, gamma = 0 and 0.5 mJ/m2, one
MPI rank each) is interrupted (SIGINT, as Ctrl-C) once its first layer has written a LAMMPS
restart file, then rerun to the end: the interrupted layer resumes from that restart file.
"""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from powderbed.cli import main
from powderbed.study import runner
from powderbed.study.config import StudyConfigError, load_study, parse_study, plan_study
from powderbed.study.runner import StudyError, classify_layer, run_study

from miniature_study import STUDY_COMMAND, miniature_study

QUICK_SWEEP = """
[base]
preset = "quick"
[sweep]
surface_energy_mJ_m2 = [0.0, 0.25, 0.5]
"""

GAMMAS = (0.0, 0.5)
# the miniature layers with the blade at 100 mm/s and 3 ms of relaxation (40 % fewer steps:
# the cohesive LAMMPS layer is the slowest fixture of the suite)
MINI_LAMMPS_STUDY = miniature_study("miniature LAMMPS study", GAMMAS,
                                    extra_overrides='"output.log_interval_s" = 0.001\n',
                                    extra_sections='\n[execution]\nengine = "lammps"\nranks = 1\n').replace(
    '"phases.blade_velocity_mm_s" = 50.0', '"phases.blade_velocity_mm_s" = 100.0').replace(
    '"phases.end_time_s" = 0.03', '"phases.end_time_s" = 0.018')
assert "= 100.0" in MINI_LAMMPS_STUDY and "= 0.018" in MINI_LAMMPS_STUDY


def _plan(text: str):
    return plan_study(parse_study(text, "study.toml"), text, "study.toml", Path("."))


def _error(text: str) -> str:
    with pytest.raises(StudyConfigError) as info:
        _plan(text)
    return str(info.value)


@pytest.mark.parametrize("execution, named", [
    ('engine = "lamps"', "'execution.engine': Input should be 'native' or 'lammps'"),
    ('engine = "lammps"\nranks = 0', "'execution.ranks': Input should be greater than or equal to 1"),
    ('engine = "lammps"\nranks = 1.5', "'execution.ranks': Input should be a valid integer"),
    ('engine = "lammps"\nranks = "2"', "'execution.ranks': Input should be a valid integer"),
    ("ranks = 2", 'execution.ranks sets the MPI ranks of the LAMMPS engine: add engine = "lammps"'),
    ('engine = "lammps"\nthreads_per_layer = 2', "give ranks instead"),
])
def test_bad_engine_or_ranks_name_the_key(execution, named):
    message = _error(QUICK_SWEEP + "[execution]\n" + execution + "\n")
    assert message.startswith("study.toml: ")
    assert named in message
    assert "Traceback" not in message


def test_every_layer_runs_on_the_engine_of_the_study():
    native = _plan(QUICK_SWEEP)
    lammps = _plan(QUICK_SWEEP + '[execution]\nengine = "lammps"\nranks = 2\n')
    assert native.engine == "native" and {layer.engine for layer in native.layers} == {"native"}
    assert lammps.engine == "lammps" and {layer.engine for layer in lammps.layers} == {"lammps"}
    assert lammps.study.execution.ranks == 2


def test_the_simulation_hash_includes_the_engine():
    """The same scenario on another engine is another simulation; the native hash is the scenario's alone."""
    native = _plan(QUICK_SWEEP)
    lammps = native.with_engine("lammps")
    for a, b in zip(native.layers, lammps.layers):
        assert a.scenario == b.scenario
        assert a.simulation_hash != b.simulation_hash
    assert lammps.with_engine("native").layers[0].simulation_hash == native.layers[0].simulation_hash
    assert native.analysis_hash == lammps.analysis_hash


def test_switching_engine_drops_the_other_engines_count():
    threads = _plan(QUICK_SWEEP + "[execution]\nthreads_per_layer = 2\n").with_engine("lammps")
    assert threads.study.execution.threads_per_layer is None and threads.engine == "lammps"
    ranks = _plan(QUICK_SWEEP + '[execution]\nengine = "lammps"\nranks = 2\n').with_engine("native")
    assert ranks.study.execution.ranks is None and ranks.engine == "native"
    with pytest.raises(StudyConfigError, match="unknown engine 'gromacs'"):
        ranks.with_engine("gromacs")


@pytest.mark.parametrize("layers, cores, workers, ranks, expected", [
    (2, 2, None, None, (2, 1)),     # two layers at once, one rank each
    (1, 2, None, None, (1, 2)),     # a single layer gets both cores as ranks
    (11, 16, None, 4, (4, 4)),      # ranks fixed: as many workers as fit
    (11, 16, 3, None, (3, 5)),      # workers fixed: cores shared among them
])
def test_workers_times_ranks_fit_the_cores(layers, cores, workers, ranks, expected):
    assert runner._allocate_lammps(layers, cores, workers, ranks) == expected


@pytest.mark.parametrize("workers, ranks", [(2, 2), (None, 3), (3, None)])
def test_oversubscribed_ranks_are_refused_before_anything_runs(tmp_path, monkeypatch, workers, ranks):
    monkeypatch.setattr(runner, "available_cores", lambda: 2)
    plan = _plan(QUICK_SWEEP).with_engine("lammps")
    with pytest.raises(StudyError, match=r"workers x ranks <= cores") as info:
        run_study(plan, tmp_path / "out", workers=workers, ranks=ranks)
    assert "this machine gives 2" in str(info.value)
    assert not (tmp_path / "out").exists()


def test_counts_of_the_other_engine_are_refused(tmp_path):
    with pytest.raises(StudyError, match="--ranks sets the MPI ranks of the LAMMPS engine"):
        run_study(_plan(QUICK_SWEEP), tmp_path / "a", ranks=2)
    with pytest.raises(StudyError, match="give --ranks instead"):
        run_study(_plan(QUICK_SWEEP).with_engine("lammps"), tmp_path / "b", threads=2)
    result = CliRunner().invoke(main, ["study", "--quick", "-o", str(tmp_path / "c"), "--ranks", "2"])
    assert result.exit_code == 2 and "--engine lammps" in result.output and "Traceback" not in result.output


def test_a_lammps_layer_resumes_from_its_restart_files(tmp_path):
    """An unfinished LAMMPS layer with a restart file resumes; without one it restarts."""
    spec = _plan(QUICK_SWEEP).with_engine("lammps").layers[0]
    directory = tmp_path / spec.name
    (directory / "lammps").mkdir(parents=True)
    (directory / "layer.json").write_text(json.dumps({"simulation_hash": spec.simulation_hash,
                                                      "status": "simulating"}))
    (directory / "checkpoint.h5").write_bytes(b"")  # a native checkpoint does not count
    assert classify_layer(spec, directory, "any") == "restart"
    (directory / "lammps" / "restart.b").write_bytes(b"")
    assert classify_layer(spec, directory, "any") == "resume"


def _wait_for(condition, process: subprocess.Popen, what: str, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, f"the study ended before {what}:\n" + process.stdout.read().decode()
        assert time.monotonic() < deadline, f"timed out waiting until {what}"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def lammps_study(tmp_path_factory):
    """The miniature LAMMPS study: interrupted once its first layer has a restart file, then rerun."""
    root = tmp_path_factory.mktemp("lammps_study")
    study_file = root / "mini_lammps.toml"
    study_file.write_text(MINI_LAMMPS_STUDY)
    out = root / "out"
    first = out / "layers" / "g0.5_s1"  # layers start by decreasing gamma
    command = [*STUDY_COMMAND, str(study_file), "-o", str(out), "--workers", "1"]

    interrupted = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for(lambda: any((first / "lammps" / name).is_file() for name in ("restart.a", "restart.b")),
              interrupted, "its first layer wrote a restart file")
    interrupted.send_signal(signal.SIGINT)
    interrupted_output = interrupted.communicate(timeout=120)[0].decode()
    record_after_interrupt = json.loads((first / "layer.json").read_text())

    rerun = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    return {"out": out, "file": study_file, "interrupted_rc": interrupted.returncode,
            "interrupted_output": interrupted_output, "record_after_interrupt": record_after_interrupt,
            "rerun": rerun.stdout}


def test_ctrl_c_stops_a_lammps_layer_and_the_rerun_resumes_it_from_its_restart_file(lammps_study):
    assert lammps_study["interrupted_rc"] == 130, lammps_study["interrupted_output"]
    assert lammps_study["record_after_interrupt"]["status"] == "simulating"
    assert "layer g0.5_s1: simulation resumed from its checkpoint" in lammps_study["rerun"]
    assert "layer g0_s1: simulation started" in lammps_study["rerun"]
    first = lammps_study["out"] / "layers" / "g0.5_s1"
    assert (first / "lammps" / "in.resume").is_file()
    assert not any((first / "lammps" / name).exists() for name in ("restart.a", "restart.b"))


def test_layers_table_says_lammps_for_every_layer(lammps_study):
    with (lammps_study["out"] / "layers.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [float(row["gamma_mJ_m2"]) for row in rows] == list(GAMMAS)
    for row in rows:
        assert row["engine"] == "lammps"
        assert int(row["n_particles_layer"]) > 0
        assert int(row["n_particles_layer"]) + int(row["removed_count"]) == _initial_count(lammps_study, row)
        assert 0.0 < float(row["phi"]) < 0.75
        assert float(row["Sq"]) >= float(row["Sa"]) > 0.0  # Sq >= Sa for any surface (Jensen)


def _initial_count(study: dict, row: dict) -> int:
    summary = json.loads((study["out"] / "layers" / row["layer"] / "summary.json").read_text())
    assert summary["engine"] == "lammps" and summary["ranks"] == 1
    return summary["n_particles_initial"]


def test_layer_records_and_report_name_the_engine(lammps_study):
    out = lammps_study["out"]
    for gamma in GAMMAS:
        record = json.loads((out / "layers" / f"g{gamma:g}_s1" / "layer.json").read_text())
        assert record["status"] == "done" and record["engine"] == "lammps" and record["ranks"] == 1
    study = json.loads((out / "study.json").read_text())
    assert study["engine"] == "lammps" and study["ranks_per_layer"] == 1
    page = (out / "report.html").read_text()
    assert "LAMMPS (pair_style granular, docs/lammps.md), 1 MPI rank(s) per layer" in page


def test_the_same_study_on_the_native_engine_is_refused_unless_forced(lammps_study):
    records = {p: p.read_text() for p in lammps_study["out"].glob("layers/*/layer.json")}
    with pytest.raises(StudyError, match=r"g0_s1 \(scenario config changed\).*--force"):
        run_study(load_study(lammps_study["file"]).with_engine("native"), lammps_study["out"])
    assert {p: p.read_text() for p in lammps_study["out"].glob("layers/*/layer.json")} == records
