"""The spreading scenario end to end on tiny systems: phases, removal, determinism, checkpoints and resume."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from powderbed.config import preset
from powderbed.io import read_frame
from powderbed.scenarios.checkpoint import read_checkpoint, write_checkpoint
from powderbed.scenarios.spreading import RunDirError, generate_powder, run_spreading

GAP = 100e-6

#: 150 particles on a 0.8 mm x 0.2 mm substrate; a faster blade keeps the test short
TINY = {
    "geometry.length_mm": 0.8, "geometry.width_mm": 0.2, "powder.region_x_mm": [0.2, 0.5],
    "powder.solid_volume_mm3": 0.006, "powder.psd.min_um": 20.0, "phases.deposition_s": 0.015,
    "phases.blade_velocity_mm_s": 50.0, "phases.end_time_s": 0.035, "output.log_interval_s": 0.0025,
    "output.snapshot_interval_s": 0.01, "numerics.threads": 1,
}
#: even smaller and shorter, for the runs that are killed and resumed
RESUMABLE = {**TINY, "powder.solid_volume_mm3": 0.003, "geometry.length_mm": 0.6, "phases.deposition_s": 0.008,
             "phases.end_time_s": 0.04, "output.checkpoint_interval_wall_s": 0.2,
             "preparation.cohesionless_deposition": True}


def _log(run_dir):
    import csv
    with (run_dir / "log.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("tiny") / "run"
    cfg = preset("quick").with_updates(TINY)
    summary = run_spreading(cfg, run_dir)
    return cfg, run_dir, summary


def test_powder_is_placed_without_overlap_inside_its_region_at_rest():
    cfg = preset("quick").with_updates(TINY)
    radii, positions = generate_powder(cfg, np.random.default_rng(cfg.seed))
    width = 0.2e-3
    d = positions[:, None, :] - positions[None, :, :]
    d[..., 1] -= width * np.rint(d[..., 1] / width)
    gap = np.sqrt((d**2).sum(-1)) - (radii[:, None] + radii[None, :])
    np.fill_diagonal(gap, np.inf)
    assert gap.min() >= 0
    assert np.all(positions[:, 0] - radii >= 0.2e-3) and np.all(positions[:, 0] + radii <= 0.5e-3)
    assert np.all(positions[:, 2] - radii >= 0) and np.all(positions[:, 2] + radii <= cfg.region_height_m())
    again = generate_powder(cfg, np.random.default_rng(cfg.seed))
    np.testing.assert_array_equal(again[1], positions)  # same seed, same powder
    other = generate_powder(cfg, np.random.default_rng(cfg.seed + 1))
    assert not np.array_equal(other[0][:10], radii[:10])


def test_phases_settle_spread_and_leave_a_layer_near_the_gap_height(tiny_run):
    cfg, run_dir, summary = tiny_run
    rows = _log(run_dir)
    by_phase = {p: [r for r in rows if r["phase"] == p] for p in ("deposition", "spreading", "relaxation")}
    assert all(by_phase.values())
    # deposition: the powder falls and comes (nearly) to rest before the blade starts
    peak = max(float(r["kinetic_energy_J"]) for r in by_phase["deposition"])
    assert float(by_phase["deposition"][-1]["kinetic_energy_J"]) < 0.01 * peak
    assert all(float(r["blade_x_mm"]) == 0.0 for r in by_phase["deposition"])
    # spreading: the blade moves at v_T and pushes the surplus off the substrate end, where it is counted
    last = by_phase["spreading"][-1]
    assert float(last["blade_x_mm"]) == pytest.approx(50.0 * (float(last["time_s"]) - 0.015), rel=1e-6)
    assert summary["removed_count"] > 0
    assert summary["n_particles"] + summary["removed_count"] == summary["n_particles_initial"]
    assert summary["blade_x_final_mm"] == pytest.approx(50.0 * (0.035 - 0.015), rel=1e-6)
    # the layer left behind the blade is about one gap thick and nothing rests above the blade's edge;
    # the blade's back face ends at x = 0.5 mm (cohesive particles may ride on it), the window stops short of it
    frame = read_frame(run_dir / "final.h5")
    top = frame.positions[:, 2] + frame.radii
    behind = (frame.positions[:, 0] > 0.1e-3) & (frame.positions[:, 0] < 0.45e-3)
    assert behind.sum() >= 15
    assert 0.6 * GAP < top[behind].max() < 1.2 * GAP
    assert frame.positions[:, 2].min() > 0  # nobody fell through the substrate
    # relaxing: 4 ms after the blade has left, this seed keeps 0.15 of the peak (0.03 at dt/4 and without
    # the dashpot caps: a handful of small particles still rolling; issue 17's open accuracy question)
    assert float(rows[-1]["kinetic_energy_J"]) < 0.25 * peak


def test_outputs_record_parameters_and_throughput(tiny_run):
    cfg, run_dir, summary = tiny_run
    for name in ("config.toml", "final.h5", "final.vtu", "summary.json", "log.csv"):
        assert (run_dir / name).exists()
    snapshots = sorted((run_dir / "snapshots").glob("snapshot_*.h5"))
    assert [read_frame(p).time for p in snapshots] == pytest.approx([0.0, 0.01, 0.02, 0.03], abs=1e-6)
    from powderbed.io.vtk import read_pvd
    listed = [t for t, _ in read_pvd(run_dir / "snapshots" / "particles.pvd")]
    assert listed == pytest.approx([0.0, 0.01, 0.02, 0.03], abs=1e-6)
    assert not (run_dir / "checkpoint.h5").exists()
    frame = read_frame(run_dir / "final.h5")
    assert frame.metadata["config"] == cfg.to_dict() and frame.metadata["seed"] == cfg.seed
    assert frame.metadata["bond_reference_diameter_um"] == pytest.approx(39.08, abs=0.01)
    assert json.loads((run_dir / "summary.json").read_text()) == summary
    assert summary["dt_over_rayleigh_time"] == pytest.approx(0.2)
    assert summary["particle_steps_per_s"] > 0 and summary["steps"] == round(0.035 / summary["dt_s"])
    # the software it was made with: the same at start and finish, so no provenance_at_finish
    assert summary["provenance"] == frame.metadata["provenance"] and "provenance_at_finish" not in summary
    assert summary["provenance"]["libraries"]["numba"] and summary["provenance"]["cpu_count"] >= 1


def test_mass_balance_of_every_log_row_and_the_summary_adds_up_to_the_powder_generated(tiny_run):
    from powderbed.scenarios.mass_balance import CATEGORIES

    cfg, run_dir, summary = tiny_run
    n0, v0 = summary["n_particles_initial"], summary["psd_sample"]["solid_volume_mm3"]
    rows = _log(run_dir)
    for row in rows:
        assert sum(int(row[f"{c}_count"]) for c in CATEGORIES) == n0
        assert sum(float(row[f"{c}_volume_mm3"]) for c in CATEGORIES) == pytest.approx(v0, rel=1e-9)
        held = int(row["layer_count"]) + int(row["under_blade_count"]) + int(row["heap_count"])
        assert held <= int(row["n_particles"])  # the engine may still hold particles beyond a bound
    # at the start everything is heap; the blade then leaves a layer and pushes the surplus past x = L
    assert int(rows[0]["heap_count"]) == n0
    balance = summary["mass_balance"]
    assert balance["total"]["count"] == n0 and balance["total"]["volume_mm3"] == pytest.approx(v0, rel=1e-9)
    assert balance["layer"]["count"] > 0 and balance["removed_x_max"]["count"] > 0
    assert balance["removed_x_min"]["count"] + balance["removed_x_max"]["count"] + \
        balance["removed_z_min"]["count"] + balance["removed_other"]["count"] >= summary["removed_count"]
    assert {c: balance[c]["count"] for c in CATEGORIES} == {c: int(rows[-1][f"{c}_count"]) for c in CATEGORIES}


def test_a_finished_run_is_never_overwritten_without_force(tiny_run):
    cfg, run_dir, _ = tiny_run
    before = (run_dir / "final.h5").read_bytes()
    with pytest.raises(RunDirError, match="--force"):
        run_spreading(cfg, run_dir)
    assert (run_dir / "final.h5").read_bytes() == before
    assert run_spreading(None, run_dir, resume=True) == json.loads((run_dir / "summary.json").read_text())


def test_checkpoint_file_round_trips_nested_state_bit_exactly(tmp_path):
    state = {"engine": {"positions": np.random.default_rng(0).random((5, 3)), "flags": np.arange(4, dtype=np.uint8),
                        "dt": 2.9e-7, "step_count": 12, "list_valid": True, "format": "x/1", "skin": None},
             "walls": [{"kind": 1}, {"kind": 0}], "rng_state": "{}"}
    path = write_checkpoint(tmp_path / "c.h5", state)
    back = read_checkpoint(path)
    np.testing.assert_array_equal(back["engine"]["positions"], state["engine"]["positions"])
    assert back["engine"]["flags"].dtype == np.uint8
    assert {k: v for k, v in back["engine"].items() if k not in ("positions", "flags")} == {
        "dt": 2.9e-7, "step_count": 12, "list_valid": True, "format": "x/1", "skin": None}
    assert back["walls"] == [{"kind": 1}, {"kind": 0}]
    assert not list(tmp_path.glob(".*tmp"))


def _simulate(args):
    code = "from powderbed.cli import main; main()"
    return subprocess.Popen([sys.executable, "-c", code, "simulate", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, process, timeout=120.0, poll_s=0.05):
    start = time.monotonic()
    while not predicate():
        if process.poll() is not None:
            raise AssertionError(f"run ended before the awaited point: {process.communicate()}")
        if time.monotonic() - start > timeout:
            process.kill()
            raise AssertionError("timed out waiting for the run")
        time.sleep(poll_s)


def _same_final_state(a, b):
    fa, fb = read_frame(a / "final.h5"), read_frame(b / "final.h5")
    for name in ("ids", "positions", "velocities", "angular_velocities", "radii"):
        np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name), err_msg=name)
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert (sa["steps"], sa["removed_count"]) == (sb["steps"], sb["removed_count"])


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ref") / "run"
    cfg = preset("quick").with_updates(RESUMABLE)
    run_spreading(cfg, run_dir)
    return cfg, run_dir


def test_bed_preparation_deposits_without_cohesion_and_spreads_with_it(uninterrupted):
    cfg, reference = uninterrupted
    from powderbed.scenarios.spreading import build_simulation
    sim, _ = build_simulation(cfg, np.random.default_rng(cfg.seed))
    assert sim.material.surface_energy == 0.0
    final = read_frame(reference / "final.h5")
    assert final.metadata["material"]["surface_energy"] == pytest.approx(0.1e-3)


def test_run_killed_mid_way_resumes_bit_identically(uninterrupted, tmp_path):
    cfg, reference = uninterrupted
    config_file = tmp_path / "run.toml"
    config_file.write_text(cfg.to_toml())
    run_dir = tmp_path / "killed"
    process = _simulate([str(config_file), "-o", str(run_dir)])
    _wait_for(lambda: (run_dir / "checkpoint.h5").exists(), process, poll_s=0.01)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (run_dir / "summary.json").exists()
    with pytest.raises(RunDirError, match="--resume"):
        run_spreading(cfg, run_dir)
    run_spreading(None, run_dir, resume=True)
    _same_final_state(reference, run_dir)
    steps = [int(r["step"]) for r in _log(run_dir)]
    assert steps == sorted(set(steps)) == [int(r["step"]) for r in _log(reference)]
    from powderbed.io.vtk import read_pvd
    assert read_pvd(run_dir / "snapshots" / "particles.pvd") == read_pvd(reference / "snapshots" / "particles.pvd")


def test_ctrl_c_writes_a_checkpoint_and_the_resumed_run_is_bit_identical(uninterrupted, tmp_path):
    cfg, reference = uninterrupted
    run_dir = tmp_path / "interrupted"
    config_file = tmp_path / "run.toml"
    config_file.write_text(cfg.with_updates({"output.checkpoint_interval_wall_s": 1e6}).to_toml())
    process = _simulate([str(config_file), "-o", str(run_dir)])
    _wait_for(lambda: (run_dir / "log.csv").exists() and len(_log(run_dir)) >= 3, process)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "checkpoint written" in err and "--resume" in err and "Traceback" not in err
    assert (run_dir / "checkpoint.h5").exists()
    resumed = subprocess.run([sys.executable, "-c", "from powderbed.cli import main; main()", "simulate",
                              "--resume", str(run_dir)], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "Finished" in resumed.stdout
    _same_final_state(reference, run_dir)


def test_summary_records_the_most_threads_the_run_used_not_the_last_count(tmp_path, monkeypatch):
    """With threads=None the kernels use one thread per PARTICLES_PER_THREAD particles, re-evaluated
    as particles leave: the summary's ``threads`` is the count at the start, ``threads_final`` the last."""
    import numba

    from powderbed.engine import simulation

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    cfg = preset("quick").with_updates({**TINY, "numerics.threads": None})
    n0 = len(generate_powder(cfg, np.random.default_rng(cfg.seed))[0])
    monkeypatch.setattr(simulation, "PARTICLES_PER_THREAD", n0 // 2)
    summary = run_spreading(cfg, tmp_path / "run")
    assert summary["n_particles"] < 2 * (n0 // 2)  # the blade pushed powder off: one thread at the end
    assert summary["threads"] == 2 and summary["threads_final"] == 1
