"""The spreading scenario run by LAMMPS on 2 MPI ranks and converted to powderbed's run directory."""

from __future__ import annotations

import csv
import json
import re
import shutil

import numpy as np
import pytest

from powderbed.config import preset
from powderbed.io import read_frame
from powderbed.lammps import LammpsNotAvailable, import_lammps_run, prepare_lammps_run, run_spreading_lammps
from powderbed.lammps import runtime as lammps_runtime
from powderbed.lammps.deck import CHECKPOINT_LOG_INTERVALS, build_deck, plan_from_config
from powderbed.scenarios.spreading import RunDirError, RunInterrupted, Schedule, generate_powder, time_step

#: a few hundred particles on a 1 mm substrate, phases shortened (blade at 100 mm/s)
TINY = {
    "geometry.length_mm": 1.0, "geometry.width_mm": 0.2, "powder.region_x_mm": [0.2, 0.8],
    "powder.solid_volume_mm3": 0.013, "powder.insertion_packing_fraction": 0.35,
    "phases.deposition_s": 0.008, "phases.blade_velocity_mm_s": 100.0, "phases.end_time_s": 0.02,
    "output.log_interval_s": 0.002, "material.surface_energy_mJ_m2": 0.0, "output.vtk": False,
}


@pytest.fixture(scope="module")
def tiny_config():
    return preset("quick").with_updates(TINY)


@pytest.fixture(scope="module")
def tiny_run(tiny_config, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("lammps_tiny")
    updates: list[dict] = []
    summary = run_spreading_lammps(tiny_config, run_dir, ranks=2, progress=updates.append)
    return run_dir, summary, updates


def test_phases_end_on_the_native_schedule_steps(tiny_config):
    """The deck's `run N upto` commands end exactly where the native engine's phases end."""
    radii, _ = generate_powder(tiny_config, np.random.default_rng(tiny_config.seed))
    dt = time_step(tiny_config, radii)
    schedule = Schedule.from_config(tiny_config, dt)
    deck = build_deck(plan_from_config(tiny_config, radii, dt))
    ends = [int(n) for n in re.findall(r"^run (\d+) upto$", deck, flags=re.MULTILINE)]
    assert ends == [schedule.deposition_end, schedule.spreading_end, schedule.end]


def test_converted_layer_on_two_ranks(tiny_run, tiny_config):
    """Every particle is counted, lies in the domain, and the spread layer stays under the blade gap."""
    run_dir, summary, _ = tiny_run
    frame = read_frame(run_dir / "final.h5")
    gap = tiny_config.geometry.gap_um * 1e-6
    length, width = tiny_config.geometry.length_mm * 1e-3, tiny_config.geometry.width_mm * 1e-3
    assert summary["ranks"] == 2
    assert len(frame) == summary["n_particles"] > 50
    assert summary["n_particles"] + summary["removed_count"] == summary["n_particles_initial"]
    x, y, z = frame.positions.T
    assert np.all(x <= length) and np.all((y >= 0) & (y < width))
    assert np.all(z - frame.radii >= -0.05 * frame.radii)  # resting on the substrate, not below it
    top = z + frame.radii
    assert top.max() <= 1.05 * gap
    in_layer = (x > 0.3 * length) & (x < 0.9 * length)
    assert np.percentile(top[in_layer], 90) > 0.5 * gap
    assert frame.metadata["engine"] == "lammps" and frame.metadata["seed"] == tiny_config.seed
    assert frame.time == pytest.approx(tiny_config.phases.end_time_s, abs=summary["dt_s"])


def test_final_mass_balance_counts_every_particle_once(tiny_run):
    """The summary's mass balance: the particles LAMMPS deleted left past x = L, the rest are classified;
    removed_count, as natively, is every particle beyond a removal bound (final.h5 leaves them out)."""
    from powderbed.scenarios.mass_balance import CATEGORIES

    run_dir, summary, _ = tiny_run
    balance = summary["mass_balance"]
    assert sum(balance[c]["count"] for c in CATEGORIES) == summary["n_particles_initial"]
    assert balance["total"]["volume_mm3"] == pytest.approx(summary["psd_sample"]["solid_volume_mm3"], rel=1e-9)
    removed = sum(balance[c]["count"] for c in CATEGORIES if c.startswith("removed"))
    assert removed == summary["removed_count"] == summary["n_particles_initial"] - summary["n_particles"]
    assert balance["layer"]["count"] + balance["under_blade"]["count"] + balance["heap"]["count"] == summary["n_particles"]
    assert balance["layer"]["count"] > 0 and balance["removed_z_min"]["count"] == 0


def test_progress_and_log_follow_thermo_output(tiny_run, tiny_config):
    """Progress reaches the end time with the blade past x = L; log.csv steps increase strictly."""
    run_dir, summary, updates = tiny_run
    last = updates[-1]
    assert last["phase"] == "relaxation" and last["step"] == summary["steps"]
    assert last["blade_x_m"] == pytest.approx(summary["blade_x_final_mm"] * 1e-3, rel=1e-6)
    # LAMMPS's atom count also holds the powder that fell off behind x = 0 onto its infinite floor
    assert last["n_particles"] == summary["n_particles"] + summary["mass_balance"]["removed_x_min"]["count"]
    with (run_dir / "log.csv").open(newline="") as f:
        steps = [int(row["step"]) for row in csv.DictReader(f)]
    assert steps[0] == 0 and steps[-1] == summary["steps"] and np.all(np.diff(steps) > 0)
    assert json.loads((run_dir / "summary.json").read_text())["n_particles"] == summary["n_particles"]
    assert "pair_style granular" in (run_dir / "lammps" / "in.spreading").read_text()


@pytest.mark.slow
def test_resume_continues_from_the_newest_restart_file(tiny_config, tmp_path):
    """Ctrl-C after the first checkpoint names the restart file; resuming from it finishes the schedule."""
    def interrupt_after_checkpoint(status: dict) -> None:
        if status["time_s"] > (CHECKPOINT_LOG_INTERVALS + 1) * tiny_config.output.log_interval_s:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted) as interrupted:
        run_spreading_lammps(tiny_config, tmp_path, ranks=2, progress=interrupt_after_checkpoint)
    assert interrupted.value.checkpoint.is_file() and not (tmp_path / "summary.json").exists()
    summary = run_spreading_lammps(None, tmp_path, ranks=2, resume=True)
    assert (tmp_path / "lammps" / "in.resume").read_text().count("read_restart") == 1
    assert summary["n_particles"] + summary["removed_count"] == summary["n_particles_initial"]
    with (tmp_path / "log.csv").open(newline="") as f:
        steps = [int(row["step"]) for row in csv.DictReader(f)]
    assert steps[-1] == summary["steps"] and np.all(np.diff(steps) > 0)


@pytest.mark.slow
def test_cohesionless_deposition_runs_the_overlay_at_zero_cutoff_then_switches_cohesion_on(tiny_config, tmp_path):
    """preparation.cohesionless_deposition on LAMMPS: the deposition's overlay has a cutoff of 0 (no pair
    evaluated), the spreading phase gets SPEC's van der Waals, and the run goes through the switch."""
    cfg = tiny_config.with_updates({"material.surface_energy_mJ_m2": 0.5, "preparation.cohesionless_deposition": True,
                                    "phases.deposition_s": 0.002, "phases.end_time_s": 0.012})
    summary = run_spreading_lammps(cfg, tmp_path, ranks=1)
    assert summary["n_particles"] + summary["removed_count"] == summary["n_particles_initial"]
    deck = (tmp_path / "lammps" / "in.spreading").read_text()
    deposition, spreading = deck.split("# phase: spreading")
    assert 'pair_coeff * * lepton/sphere "0*r" 0\n' in deposition and "max(s,0)" not in deposition
    assert "max(s,0)" in spreading and "jkr" in spreading


def test_missing_lammps_names_the_optional_extra(monkeypatch, tiny_config, tmp_path):
    """Without the lammps wheel the error says which extra to install."""
    monkeypatch.setattr(lammps_runtime.util, "find_spec", lambda name: None)
    lammps_runtime.find_runtime.cache_clear()
    try:
        with pytest.raises(LammpsNotAvailable, match=r"powderbed\[lammps\]"):
            run_spreading_lammps(tiny_config, tmp_path)
    finally:
        lammps_runtime.find_runtime.cache_clear()


def test_outputs_rebuilt_from_lammps_files_alone_equal_the_run(tiny_run, tmp_path):
    """A cluster run copied back (config, LAMMPS log, final dump) converts to the same final.h5."""
    run_dir, summary, _ = tiny_run
    original = read_frame(run_dir / "final.h5")
    copied = tmp_path / "from_cluster"
    (copied / "lammps").mkdir(parents=True)
    shutil.copy(run_dir / "config.toml", copied)
    for name in ("log.lammps", "final.lammpstrj"):
        shutil.copy(run_dir / "lammps" / name, copied / "lammps")
    imported = import_lammps_run(copied)
    frame = read_frame(copied / "final.h5")
    assert imported["n_particles"] == summary["n_particles"] and imported["ranks"] == 2
    np.testing.assert_array_equal(frame.ids, original.ids)
    np.testing.assert_array_equal(frame.positions, original.positions)
    with (copied / "log.csv").open(newline="") as f:
        assert int(list(csv.DictReader(f))[-1]["step"]) == summary["steps"]


def test_prepared_deck_holds_the_native_initial_powder(tiny_config, tmp_path):
    """prepare_lammps_run writes the data file of exactly the powder the native engine would start from."""
    deck = prepare_lammps_run(tiny_config, tmp_path)
    radii, positions = generate_powder(tiny_config, np.random.default_rng(tiny_config.seed))
    data = (tmp_path / "lammps" / "initial.data").read_text()
    atoms = np.loadtxt(data.split("Atoms # sphere")[1].strip().splitlines())
    assert len(re.findall(r"^run \d+ upto$", deck.read_text(), flags=re.MULTILINE)) == 3 and f"{len(radii)} atoms" in data
    np.testing.assert_allclose(atoms[:, 2], 2 * radii, rtol=1e-15)
    np.testing.assert_allclose(atoms[:, 4:7], positions, rtol=1e-15)


def test_importing_without_the_lammps_output_names_the_missing_file(tiny_config, tmp_path):
    """A prepared run whose LAMMPS output was not copied back gives one error naming the file."""
    prepare_lammps_run(tiny_config, tmp_path)
    with pytest.raises(RunDirError, match="lammps/log.lammps is missing"):
        import_lammps_run(tmp_path)


def test_a_dump_between_two_deletions_leaves_out_the_particles_past_the_substrate(tiny_config, tmp_path):
    # fix evaporate deletes particles past x = L every 100 steps: a snapshot between two deletions
    # can hold one 1 um past L (seen in a resumed study layer); it counts as removed, as natively
    from powderbed.io import Box, ParticleFrame, write_frame
    from powderbed.lammps.run import read_lammps_dump

    radii, _ = generate_powder(tiny_config, np.random.default_rng(tiny_config.seed))
    plan = plan_from_config(tiny_config, radii, time_step(tiny_config, radii))
    length = plan.length
    frame = ParticleFrame(positions=[[0.2e-3, 0.1e-3, 30e-6], [0.5e-3, 0.1e-3, 30e-6], [length + 1e-6, 0.1e-3, 30e-6]],
                          radii=[20e-6, 20e-6, 20e-6], ids=[1, 2, 3],
                          box=Box(lo=(-1e-4, 0.0, -1e-4), hi=(length + 1e-4, plan.width, 1e-3),
                                  periodic=(False, True, False)))
    write_frame(frame, tmp_path / "snap.lammpstrj", format="lammps")
    read = read_lammps_dump(tmp_path / "snap.lammpstrj", plan)
    assert read.ids.tolist() == [0, 1]
    read.validate()  # inside the native box [0, L]


def test_a_dump_leaves_out_the_powder_that_fell_off_behind_the_substrate_as_the_native_engine_removes_it(
        tiny_config, tmp_path):
    # the deck's floor is an infinite plane: powder that fell off behind x = 0 stays in the LAMMPS run
    # (seen: 270 of 932 quick-preset particles at gamma = 0, one at x = -15 mm); natively it is removed
    # at x = 0, so final.h5 leaves it out and only the mass balance (keep_removed) counts it
    from powderbed.io import Box, ParticleFrame, write_frame
    from powderbed.lammps.run import read_lammps_dump

    radii, _ = generate_powder(tiny_config, np.random.default_rng(tiny_config.seed))
    plan = plan_from_config(tiny_config, radii, time_step(tiny_config, radii))
    below = -plan.max_diameter - 1e-6
    frame = ParticleFrame(positions=[[0.2e-3, 0.1e-3, 30e-6], [-15e-3, 0.1e-3, 20e-6], [-1e-6, 0.1e-3, 20e-6],
                                     [0.3e-3, 0.1e-3, below]],
                          radii=[20e-6] * 4, ids=[1, 2, 3, 4],
                          box=Box(lo=(-16e-3, 0.0, -1e-3), hi=(plan.length, plan.width, 1e-3),
                                  periodic=(False, True, False)))
    write_frame(frame, tmp_path / "final.lammpstrj", format="lammps")
    read = read_lammps_dump(tmp_path / "final.lammpstrj", plan)
    assert read.ids.tolist() == [0]
    assert tuple(read.box.lo) == (0.0, 0.0, 0.0)
    read.validate()
    kept = read_lammps_dump(tmp_path / "final.lammpstrj", plan, keep_removed=True)
    assert kept.ids.tolist() == [0, 1, 2, 3]
    assert kept.box.lo[0] == -15e-3 - 20e-6 and kept.box.lo[2] == below
    kept.validate()
