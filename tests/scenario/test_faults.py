"""Fault injection: bad inputs, full disks, foreign files, signals; each is one clear message and a kept state.

Most cases run the installed commands (in-process, through click) on what ``simulate`` itself
writes: one tiny run, shared by the module.  A full disk is simulated by a file system that
refuses writes with ENOSPC (as a full tmpfs does) for the files chosen by the test.
"""

import errno
import json
import os
import shutil
import signal
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

import powderbed.atomic
from powderbed.cli import main
from powderbed.config import ConfigError, load_config, preset
from powderbed.io import FormatError, read_frame
from powderbed.scenarios.checkpoint import read_checkpoint, write_checkpoint
from powderbed.scenarios.rundir import MANIFEST, RunDir, RunDirError

#: about 70 particles on a 0.6 mm x 0.2 mm substrate, a few thousand steps
FAST = """base = "quick"
[geometry]
length_mm = 0.6
width_mm = 0.2
[powder]
region_x_mm = [0.2, 0.5]
solid_volume_mm3 = 0.003
[powder.psd]
min_um = 20.0
[phases]
deposition_s = 0.002
blade_velocity_mm_s = 100.0
end_time_s = 0.0085
[output]
log_interval_s = 0.0005
[numerics]
threads = 1
"""


def _cli(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _stale_temporaries(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.rglob(".*") if p.is_file() and p.name != MANIFEST)


@pytest.fixture(scope="module")
def fast_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "fast.toml"
    path.write_text(FAST)
    return path


@pytest.fixture(scope="module")
def finished_run(fast_config, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("fast") / "run"
    result = _cli("simulate", fast_config, "-o", run_dir)
    assert result.exit_code == 0, result.output
    return run_dir


class _FullDisk:
    """Writes to files whose name contains one of ``names`` fail with ENOSPC after ``allowed`` such files."""

    def __init__(self, names, allowed=0):
        self.names, self.allowed, self.refused = tuple(names), allowed, []

    def open(self, file, mode="r", *args, **kwargs):
        handle = open(file, mode, *args, **kwargs)
        if "w" in mode and any(name in Path(file).name for name in self.names):
            if self.allowed > 0:
                self.allowed -= 1
            else:
                self.refused.append(Path(file))
                real_write = handle.write

                def write(data):
                    real_write(bytes(data)[: len(data) // 2])  # part of it fits, then the disk is full
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                handle.write = write
        return handle


# ---- 1. convert of what simulate writes -------------------------------------------------------
def test_convert_reads_every_file_simulate_writes(finished_run, tmp_path):
    out = tmp_path / "final.dump"
    result = _cli("convert", finished_run / "final.h5", out)
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output and f"wrote {out}" in result.output
    back, original = read_frame(out), read_frame(finished_run / "final.h5")
    np.testing.assert_allclose(back.positions, original.positions, rtol=1e-15)


def test_convert_of_a_dump_without_particles_writes_an_empty_file(tmp_path):
    dump = tmp_path / "empty.dump"
    dump.write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n0\nITEM: BOX BOUNDS ff pp ff\n0 1e-3\n0 1e-3\n0 1e-3\n"
                    "ITEM: ATOMS id x y z radius\n")
    result = _cli("convert", dump, tmp_path / "empty.h5")
    assert result.exit_code == 0, result.output
    assert "read 0 particles" in result.output and len(read_frame(tmp_path / "empty.h5")) == 0


# ---- 2. a full disk -------------------------------------------------------------------------
def test_a_checkpoint_that_meets_a_full_disk_keeps_the_last_one_and_no_temporary(tmp_path, monkeypatch):
    path = write_checkpoint(tmp_path / "checkpoint.h5", {"step": 1, "x": np.arange(3.0)})
    disk = _FullDisk(["checkpoint"])
    monkeypatch.setattr(powderbed.atomic, "open", disk.open, raising=False)
    with pytest.raises(powderbed.atomic.DiskFullError) as info:
        write_checkpoint(path, {"step": 2, "x": np.arange(1e5)})
    assert str(path) in str(info.value) and "no space left" in str(info.value)
    assert read_checkpoint(path)["step"] == 1
    assert os.listdir(tmp_path) == ["checkpoint.h5"]


def test_a_full_disk_stops_the_run_with_one_message_and_resume_continues_from_the_last_checkpoint(
        fast_config, finished_run, tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    disk = _FullDisk(["checkpoint"], allowed=1)  # the first checkpoint fits, the second does not
    monkeypatch.setattr(powderbed.atomic, "open", disk.open, raising=False)
    result = _cli("simulate", fast_config, "-o", run_dir, "--set", "output.checkpoint_interval_wall_s=1e-3")
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert result.output.count("Error:") == 1 and "no space left" in result.output
    assert str(run_dir / "checkpoint.h5") in result.output
    assert read_checkpoint(run_dir / "checkpoint.h5")["engine"]["step_count"] > 0  # the good one is kept
    assert _stale_temporaries(run_dir) == []
    # a writer killed mid-write leaves its temporary behind; --resume removes it
    (run_dir / ".final.h5.4242.tmp").write_bytes(b"half")
    monkeypatch.undo()
    resumed = _cli("simulate", "--resume", run_dir)
    assert resumed.exit_code == 0, resumed.output
    assert _stale_temporaries(run_dir) == []
    same, reference = read_frame(run_dir / "final.h5"), read_frame(finished_run / "final.h5")
    np.testing.assert_array_equal(same.positions, reference.positions)


def test_a_full_disk_while_writing_final_vtu_is_one_message(fast_config, tmp_path, monkeypatch):
    import powderbed.io.vtk as vtk

    def full(name, *args, **kwargs):
        Path(name + ".vtu").write_bytes(b"<?xml")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(vtk, "pointsToVTK", full)
    run_dir = tmp_path / "run"
    result = _cli("simulate", fast_config, "-o", run_dir)
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output and "no space left" in result.output
    assert str(run_dir / "final.vtu") in result.output
    assert _stale_temporaries(run_dir) == [] and not (run_dir / "final.vtu").exists()


# ---- 3. --force removes only what a run made ---------------------------------------------------
def test_force_keeps_a_users_own_files_beside_the_run(finished_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    (run_dir / "snapshots").mkdir()
    (run_dir / "snapshots" / "mine.txt").write_text("my notes")
    (run_dir / "notes.txt").write_text("mine too")
    assert RunDir(run_dir).prepare(resume=False, force=True) == "new"
    assert sorted(p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*")) == [
        "notes.txt", "snapshots", "snapshots/mine.txt"]


def test_a_users_own_log_is_not_an_unfinished_run_and_is_never_overwritten(fast_config, tmp_path):
    run_dir = tmp_path / "mine"
    run_dir.mkdir()
    (run_dir / "log.csv").write_text("my,own\n")
    for extra in ([], ["--force"]):
        result = _cli("simulate", fast_config, "-o", run_dir, *extra)
        assert result.exit_code == 2 and "unfinished run" not in result.output
        assert "log.csv" in result.output and "no powderbed run" in result.output
    assert sorted(os.listdir(run_dir)) == ["log.csv"] and (run_dir / "log.csv").read_text() == "my,own\n"


def test_analyze_does_not_overwrite_an_earlier_analysis_without_force(finished_run, tmp_path):
    out = tmp_path / "analysis"
    out.mkdir()
    (out / "metrics.json").write_text("{}")
    args = ["analyze", finished_run / "final.h5", "-o", out, "--no-figures", "--strip-length-mm", "0.2"]
    refused = _cli(*args)
    assert refused.exit_code == 2 and "--force" in refused.output
    assert (out / "metrics.json").read_text() == "{}"
    forced = _cli(*args, "--force")
    assert forced.exit_code == 0, forced.output
    assert json.loads((out / "metrics.json").read_text())["global"]["n_particles"] > 0


def test_refusals_name_the_flag_only(finished_run):
    with pytest.raises(RunDirError) as info:
        RunDir(finished_run).prepare(resume=False, force=False)
    assert "--force" in str(info.value) and "force=True" not in str(info.value)


# ---- 4. invalid data is refused -----------------------------------------------------------------
def _corrupted(finished_run, tmp_path, change):
    path = tmp_path / "bad.h5"
    shutil.copy(finished_run / "final.h5", path)
    with h5py.File(path, "r+") as f:
        change(f)
    return path


def test_an_h5_file_with_a_repeated_id_is_refused(finished_run, tmp_path):
    def repeat(f):
        ids = f["particles/ids"][()]
        ids[1] = ids[0]
        f["particles/ids"][...] = ids
    with pytest.raises(FormatError, match="appears 2 times"):
        read_frame(_corrupted(finished_run, tmp_path, repeat))


@pytest.mark.parametrize("fmt", ["h5", "dump"])
def test_a_particle_outside_the_box_along_x_is_refused_and_not_converted(finished_run, tmp_path, fmt):
    def outside(f):
        positions = f["particles/positions"][()]
        positions[0, 0] = f["box/hi"][0] + 1e-4
        f["particles/positions"][...] = positions
    path = _corrupted(finished_run, tmp_path, outside)
    if fmt == "dump":
        text = (tmp_path / "ok.dump")
        assert _cli("convert", finished_run / "final.h5", text).exit_code == 0
        lines = text.read_text().splitlines()
        header = lines.index(next(line for line in lines if line.startswith("ITEM: ATOMS")))
        columns = lines[header].split()[2:]
        row = lines[header + 1].split()
        row[columns.index("x")] = "0.01"
        lines[header + 1] = " ".join(row)
        path = tmp_path / "bad.dump"
        path.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match="outside the box along x"):
        read_frame(path)
    result = _cli("convert", path, tmp_path / "out.xyz")
    assert result.exit_code == 2 and "outside the box along x" in result.output
    assert not (tmp_path / "out.xyz").exists()


@pytest.mark.parametrize("key, value", [("seed", True), ("output.vtk", "yes"), ("geometry.substrate_cohesion", 1),
                                        ("geometry.gap_um", "100"), ("numerics.threads", 1.0)])
def test_values_of_the_wrong_type_are_refused(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        preset("quick").with_updates({key: value})


def test_wrong_types_in_a_file_are_refused_with_the_key(tmp_path):
    for line, key in (("seed = true", "seed"), ('[output]\nvtk = "yes"', "output.vtk"),
                      ("[geometry]\nsubstrate_cohesion = 1", "geometry.substrate_cohesion")):
        path = tmp_path / "bad.toml"
        path.write_text(f'base = "quick"\n{line}\n')
        with pytest.raises(ConfigError, match=key):
            load_config(path)


def test_vdw_reach_below_its_cut_off_is_refused():
    with pytest.raises(ConfigError, match="material.vdw_max_distance_um.*below the cut-off"):
        preset("quick").with_updates({"material.vdw_max_distance_um": 1e-5})
    assert preset("quick").with_updates({"material.vdw_max_distance_um": 1e-3}).material.vdw_max_distance_um == 1e-3


@pytest.mark.parametrize("text", ["", "# nothing\n", "[geometry]\n[material]\n", "seed = 2\n"])
def test_a_config_that_names_no_base_and_is_not_complete_starts_nothing(text, tmp_path):
    path = tmp_path / "run.toml"
    path.write_text(text)
    result = _cli("simulate", path, "-o", tmp_path / "run")
    assert result.exit_code == 2 and 'base = "quick"' in result.output and "reference" in result.output
    assert not (tmp_path / "run").exists()


def test_a_config_with_a_base_or_complete_loads(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('base = "quick"\nseed = 2\n')
    assert load_config(path) == preset("quick").with_updates({"seed": 2})
    path.write_text(preset("quick").to_toml())
    assert load_config(path) == preset("quick")


# ---- 5. messages instead of tracebacks --------------------------------------------------------
def test_more_threads_than_the_machine_has_are_refused_before_anything_is_written(fast_config, tmp_path):
    from powderbed.backends import available_threads

    too_many = available_threads() + 1
    run_dir = tmp_path / "run"
    result = _cli("simulate", fast_config, "-o", run_dir, "--set", f"numerics.threads={too_many}")
    assert result.exit_code == 2 and "numerics.threads" in result.output and "Traceback" not in result.output
    assert not run_dir.exists()
    too_many_file = tmp_path / "threads.toml"
    too_many_file.write_text(FAST.replace("threads = 1", f"threads = {too_many}"))
    checked = _cli("config", "check", too_many_file)
    assert checked.exit_code == 0 and "Warning: numerics.threads" in checked.output  # valid, not runnable here
    # a run started elsewhere with more threads: resuming it here says so
    run = RunDir(run_dir)
    run.start(load_config(fast_config).with_updates({"numerics.threads": too_many}))
    resumed = _cli("simulate", "--resume", run_dir)
    assert resumed.exit_code == 2 and "numerics.threads" in resumed.output and "Traceback" not in resumed.output


def test_an_output_path_below_a_regular_file_is_one_message(fast_config, finished_run, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for args in (["simulate", fast_config, "-o", blocker / "x"],
                 ["analyze", finished_run / "final.h5", "-o", blocker / "x"],
                 ["demo", "-o", blocker / "x", "--particles", "10"]):
        result = _cli(*args)
        assert result.exit_code == 2, (args, result.output)
        assert "is a file, not a directory" in result.output and "Traceback" not in result.output


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs procfs")
def test_an_output_directory_on_procfs_is_one_message(fast_config):
    result = _cli("simulate", fast_config, "-o", "/proc/powderbed_run")
    assert result.exit_code == 2 and "/proc/powderbed_run" in result.output and "Traceback" not in result.output


def test_study_files_that_are_binary_empty_or_the_null_device_are_clear_errors(tmp_path):
    binary = tmp_path / "study.toml"
    binary.write_bytes(b"\x89HDF\r\n\x1a\n\xff\xfe")
    result = _cli("study", binary, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "not a text file" in result.output and "Traceback" not in result.output
    result = _cli("study", os.devnull, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "empty" in result.output and "does not exist" not in result.output


def test_a_byte_order_mark_is_not_part_of_the_config(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeffbase = \"quick\"\nseed = 3\n".encode("utf-8"))
    assert load_config(path).seed == 3


# ---- 6. consistency ---------------------------------------------------------------------------
def test_an_unknown_study_key_gets_a_did_you_mean_and_exit_code_2(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text('[base]\npreset = "quick"\n[sweep]\nsurface_energy_mJ_m2 = [0.1]\nseed = [1]\n')
    result = _cli("study", path, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "did you mean 'seeds'" in result.output


def test_nan_is_reported_as_not_finite():
    with pytest.raises(ConfigError, match=r"'geometry\.gap_um': must be a finite number \(got nan\)"):
        preset("quick").with_updates({"geometry.gap_um": float("nan")})


# ---- 7. SIGTERM -----------------------------------------------------------------------------
def test_sigterm_writes_a_checkpoint_and_exits_143(fast_config, finished_run, tmp_path, monkeypatch):
    import powderbed.scenarios.progress as progress

    class TermOnThirdUpdate(progress.RunProgress):
        calls = 0

        def __call__(self, status):
            type(self).calls += 1
            if type(self).calls == 3:
                os.kill(os.getpid(), signal.SIGTERM)  # as a batch scheduler does before the kill
            return super().__call__(status)

    monkeypatch.setattr(progress, "RunProgress", TermOnThirdUpdate)
    handler = signal.getsignal(signal.SIGTERM)
    run_dir = tmp_path / "run"
    result = _cli("simulate", fast_config, "-o", run_dir, "--set", "output.checkpoint_interval_wall_s=1e6")
    assert result.exit_code == 143, result.output
    assert "checkpoint written" in result.output and "--resume" in result.output
    assert (run_dir / "checkpoint.h5").is_file() and not (run_dir / "summary.json").exists()
    assert signal.getsignal(signal.SIGTERM) is handler  # the run's handler lasts only as long as the run
    monkeypatch.undo()
    assert _cli("simulate", "--resume", run_dir).exit_code == 0
    np.testing.assert_array_equal(read_frame(run_dir / "final.h5").positions,
                                  read_frame(finished_run / "final.h5").positions)


def test_an_interrupted_study_exits_with_the_signal_code():
    from powderbed.errors import exit_code
    from powderbed.study.runner import StudyInterrupted

    assert StudyInterrupted("x", signal.SIGTERM).exit_code == 143 == exit_code(StudyInterrupted("x", signal.SIGTERM))
    assert StudyInterrupted("x").exit_code == 130


def test_layers_stopped_by_a_signal_to_their_worker_alone_are_reported_as_interrupted_not_failed():
    from powderbed.study.runner import StudyError, StudyInterrupted, raise_for_unfinished

    raise_for_unfinished({"g0_s1": ("done", {})})  # all finished: nothing to say
    with pytest.raises(StudyInterrupted, match="1 layer.s. interrupted, with a checkpoint: g0.5_s1; rerun the same") as e:
        raise_for_unfinished({"g0_s1": ("done", {}), "g0.5_s1": ("interrupted", "checkpoint written; rerun to resume")})
    assert e.value.exit_code == 130 and "error.txt" not in str(e.value)
    with pytest.raises(StudyError, match=r"1 layer\(s\) failed \(g0_s1: ValueError: bad\)\. Tracebacks are in "
                                         r"layers/<name>/error.txt\. 1 layer\(s\) interrupted, with a checkpoint: "
                                         r"g0.5_s1\.") as e:
        raise_for_unfinished({"g0_s1": ("failed", "ValueError: bad"), "g0.5_s1": ("interrupted", "checkpoint")})
    assert not isinstance(e.value, StudyInterrupted)


def test_a_study_worker_that_gets_sigterm_checkpoints_its_layer(fast_config, tmp_path):
    import multiprocessing as mp
    from queue import Empty

    from powderbed.analysis.layer import AnalysisOptions
    from powderbed.study.config import LayerSpec
    from powderbed.study.layout import read_record
    from powderbed.study.runner import LayerTask, _layer_main

    scenario = load_config(fast_config).with_updates({"output.checkpoint_interval_wall_s": 1e6,
                                                     "phases.end_time_s": 0.05})
    spec = LayerSpec(name="g0.1_s1", gamma_mJ_m2=0.1, bond_number=scenario.bond_number(), seed=1, scenario=scenario)
    task = LayerTask(spec, tmp_path / "layer", "simulate", AnalysisOptions(), "hash",
                     scenario.powder.psd.bond_reference_diameter(), threads=1)
    context = mp.get_context("spawn")
    queue = context.Queue()
    worker = context.Process(target=_layer_main, args=(task, queue, os.getpid()), daemon=True)
    worker.start()

    def receive():
        while True:
            try:
                return queue.get(timeout=0.5)
            except Empty:
                assert worker.is_alive(), f"the worker ended with exit code {worker.exitcode} and no message"

    try:
        kind, name, message = receive()
        while "time_s" not in message or message["time_s"] <= 0:  # the simulation is under way
            kind, name, message = receive()
        os.kill(worker.pid, signal.SIGTERM)  # a batch scheduler signals every process of the job
        while kind == "progress":
            kind, name, message = receive()
    finally:
        worker.join(300)
    assert (kind, name) == ("interrupted", "g0.1_s1"), message
    assert worker.exitcode == 0
    assert read_checkpoint(task.directory / "checkpoint.h5")["engine"]["step_count"] > 0
    assert read_record(task.directory)["status"] == "simulating"  # a rerun resumes it


def test_a_run_never_overwrites_a_file_it_did_not_make_in_its_own_folders(tmp_path):
    run = RunDir(tmp_path / "run")
    run.start(preset("quick"))
    (run.path / "snapshots").mkdir()
    (run.path / "snapshots" / "snapshot_000000.h5").write_text("mine")
    with pytest.raises(RunDirError, match="snapshot_000000.h5 exists but the run"):
        run.record("snapshots/snapshot_000000.h5")
    run.record("snapshots/snapshot_000001.h5")  # a new name is fine
    assert (run.path / "snapshots" / "snapshot_000000.h5").read_text() == "mine"
