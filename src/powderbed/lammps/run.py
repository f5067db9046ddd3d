"""Running the spreading scenario on LAMMPS and converting its output to powderbed's run directory.

`run_spreading_lammps(cfg, run_dir, ranks)` generates the same initial powder as the native
engine (`powderbed.scenarios.spreading.generate_powder`, same seed), writes the data file and
the input deck to run_dir/lammps/, runs them on `ranks` MPI ranks of the mpich wheel, turns
the thermo output into progress callbacks and log.csv rows, and converts the final dump into
the files a native run leaves (config.toml, log.csv, final.h5, final.vtu, summary.json), so
`powderbed analyze` and `study` read it unchanged.
"""

from __future__ import annotations

import csv
import math
import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from powderbed.atomic import write_text
from powderbed.config import ScenarioConfig, load_config
from powderbed.io import Box, ParticleFrame, read_frame, write_frame
from powderbed.lammps.datafile import write_sphere_data
from powderbed.lammps.deck import (DATA_FILE, DECK_FILE, FINAL_DUMP, RESTART_FILES, RESUME_DECK_FILE,
                                   SNAPSHOT_DUMP, THERMO_COLUMNS, SpreadingPlan, build_deck, plan_from_config)
from powderbed.lammps.model import required_packages
from powderbed.lammps.runtime import LammpsResult, LammpsRuntime, find_runtime, require_packages, run_lammps
from powderbed.scenarios.rundir import FINAL, FINAL_VTK, LOG, SNAPSHOTS, RunDir, RunDirError, run_summary
from powderbed.scenarios.mass_balance import mass_balance
from powderbed.scenarios.spreading import (LOG_COLUMNS, RunInterrupted, generate_powder, removal_bounds, run_metadata,
                                           time_step)

#: files LAMMPS itself writes into the run directory (recorded in the manifest before it runs)
LAMMPS_OUTPUTS = (*RESTART_FILES, "lammps/log.lammps", FINAL_DUMP, RESUME_DECK_FILE)


def restart_step(runtime: LammpsRuntime, restart_file: Path) -> int | None:
    """Time step stored in a LAMMPS restart file, or None if LAMMPS cannot read it (e.g. half written)."""
    if not restart_file.is_file():
        return None
    completed = subprocess.run([str(runtime.executable), "-r2info", restart_file.name], capture_output=True,
                               text=True, env=runtime.environment(), cwd=restart_file.parent)
    for line in completed.stdout.splitlines():
        if line.startswith("Current timestep number ="):
            return int(line.split("=")[1])
    return None


def latest_restart(runtime: LammpsRuntime, run_dir: Path) -> tuple[str, int] | None:
    """(restart file relative to run_dir, its time step) of the newest readable checkpoint, or None."""
    found = [(step, name) for name in RESTART_FILES
             if (step := restart_step(runtime, run_dir / name)) is not None]
    if not found:
        return None
    step, name = max(found)
    return name, step


class _ThermoMonitor:
    """Turns LAMMPS thermo lines into log.csv rows (native columns) and progress callbacks."""

    def __init__(self, plan: SpreadingPlan, n_initial: int, log_path: Path, resume_step: int | None,
                 progress: Callable[[dict], None] | None, live: bool = True):
        """`live` False: lines come from a finished run's log, so wall times and rates are unknown (NaN)."""
        self.plan, self.n_initial, self.progress, self.live = plan, n_initial, progress, live
        self.started = time.perf_counter()
        self.wall_before = 0.0
        self.last: dict | None = None
        self.rows: list[tuple[int, int]] = []  # (step, n_particles) of every log row, for particle-steps
        kept = []
        if resume_step is not None and log_path.exists():
            with log_path.open(newline="") as f:
                kept = [row for row in csv.DictReader(f) if int(row["step"]) <= resume_step]
            if kept:
                self.wall_before = float(kept[-1]["wall_s"])
        self.rows = [(int(row["step"]), int(row["n_particles"])) for row in kept]
        self._previous: tuple[int, float] | None = None
        self.steps_per_s = math.nan
        self._file = log_path.open("w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=LOG_COLUMNS)
        self._writer.writeheader()
        self._writer.writerows(kept)

    def close(self) -> None:
        self._file.close()

    def __call__(self, line: str) -> None:
        fields = line.split()
        if len(fields) != len(THERMO_COLUMNS) or not fields[0].isdigit():
            return
        try:
            step, sim_time, atoms, ke, erot, blade_x = (float(v) for v in fields)
        except ValueError:
            return
        step, atoms = int(step), int(atoms)
        if self.rows and step <= self.rows[-1][0]:
            return  # each run command repeats the thermo line of its first step
        now = time.perf_counter()
        if self._previous is None or not self.live:
            self._previous = (step, now)
        elif step - self._previous[0] >= max(1, self.plan.log_every // 2) and now > self._previous[1]:
            # phase ends add rows a few steps apart, whose wall time is mostly LAMMPS's run setup
            self.steps_per_s = (step - self._previous[0]) / (now - self._previous[1])
            self._previous = (step, now)
        steps_per_s = self.steps_per_s
        wall = self.wall_before + now - self.started if self.live else math.nan
        self.rows.append((step, atoms))
        status = {
            "phase": self.plan.phase_at(step), "step": step, "end_step": self.plan.end_step,
            "time_s": sim_time, "end_time_s": self.plan.end_step * self.plan.dt, "blade_x_m": blade_x,
            "n_particles": atoms, "removed": self.n_initial - atoms, "kinetic_energy_J": ke + erot,
            "steps_per_s": steps_per_s,
            "eta_s": (self.plan.end_step - step) / steps_per_s if steps_per_s > 0 else math.nan,
        }
        self.last = status
        self._writer.writerow({
            "step": step, "time_s": repr(sim_time), "phase": status["phase"], "blade_x_mm": repr(blade_x * 1e3),
            "n_particles": atoms, "removed": status["removed"], "kinetic_energy_J": repr(status["kinetic_energy_J"]),
            "wall_s": f"{wall:.3f}", "steps_per_s": f"{steps_per_s:.1f}",
        })
        self._file.flush()
        if self.progress is not None:
            self.progress(status)

    def particle_steps(self) -> float:
        """Particle-steps of the whole run: trapezoidal sum of the particle count over the log rows."""
        if len(self.rows) < 2:
            return 0.0
        steps, counts = np.array(self.rows, dtype=np.float64).T
        return float(np.sum(np.diff(steps) * 0.5 * (counts[1:] + counts[:-1])))


def read_lammps_dump(path: Path, plan: SpreadingPlan, keep_removed: bool = False) -> ParticleFrame:
    """A LAMMPS dump of the run as a ParticleFrame in the scenario's box, ids 0..N-1 as in the initial powder.

    The box is the native one, [0, L] x [0, W) x [0, domain top] (x lo lower where a sphere
    reaches behind x = 0). Particles outside the native
    engine's removal bounds (centre behind x = 0, past x = L or below z = -2 R_max) are left out, as
    the native engine removes them at once: `fix evaporate` deletes them past x = L only every
    REMOVAL_EVERY steps, and the deck's floor is an infinite plane, so powder that fell off behind
    x = 0 stays in the LAMMPS run (docs/lammps.md). ``keep_removed``: keep the particles behind
    x = 0 and below the floor, in a box extended to them (for the final mass balance).
    """
    frame = _subset(read_frame(path, format="lammps"), lambda positions: positions[:, 0] <= plan.length)
    frame.ids = frame.ids - 1
    frame.positions[:, 1] %= plan.width  # LAMMPS may print y = W for a particle on the periodic face
    return _in_native_box(frame, plan) if keep_removed else without_removed(frame, plan)


def without_removed(frame: ParticleFrame, plan: SpreadingPlan) -> ParticleFrame:
    """``frame`` (read with ``keep_removed``) without the particles behind x = 0 or below z = -2 R_max."""
    return _in_native_box(_subset(frame, lambda positions: (positions[:, 0] >= 0.0)
                                  & (positions[:, 2] >= -plan.max_diameter)), plan)


def _subset(frame: ParticleFrame, inside) -> ParticleFrame:
    """``frame`` with the particles whose positions satisfy ``inside(positions)`` (itself if all do)."""
    keep = inside(frame.positions)
    if keep.all():
        return frame
    return ParticleFrame(positions=frame.positions[keep], radii=frame.radii[keep], box=frame.box, ids=frame.ids[keep],
                         velocities=None if frame.velocities is None else frame.velocities[keep],
                         angular_velocities=None if frame.angular_velocities is None
                         else frame.angular_velocities[keep], time=frame.time, metadata=frame.metadata)


def _in_native_box(frame: ParticleFrame, plan: SpreadingPlan) -> ParticleFrame:
    """``frame`` in the box [0, L] x [0, W) x [0, domain top], lowered where a sphere reaches behind x = 0
    or a centre lies below the floor, raised to the highest sphere."""
    lo = np.array([0.0, 0.0, 0.0])
    top = plan.domain_height
    if len(frame):
        lo[0] = min(0.0, float(np.min(frame.positions[:, 0] - frame.radii)))
        lo[2] = min(0.0, float(np.min(frame.positions[:, 2])))  # 0 unless a centre is below the floor
        top = max(top, float(np.max(frame.positions[:, 2] + frame.radii)))
    frame.box = Box(lo=tuple(lo), hi=(plan.length, plan.width, top), periodic=(False, True, False))
    return frame


def _convert_snapshots(run: RunDir, plan: SpreadingPlan, metadata: dict) -> None:
    """LAMMPS snapshot dumps -> snapshots/snapshot_<index>.h5 as the native engine names them."""
    run_dir = run.path
    run.record_folder(SNAPSHOTS)
    dumps = (run_dir / SNAPSHOT_DUMP).parent
    for dump in sorted(dumps.glob("snap.*.lammpstrj")):
        step = int(dump.name.split(".")[1])
        frame = read_lammps_dump(dump, plan)
        frame.metadata = {**metadata, "step": step, "removed_count": metadata["psd_sample"]["count"] - len(frame)}
        name = f"{SNAPSHOTS}/snapshot_{step // plan.snapshot_every:06d}.h5"
        run.record(name)
        write_frame(frame, run_dir / name)


def _scenario(cfg: ScenarioConfig) -> tuple[np.ndarray, np.ndarray, SpreadingPlan, dict, str]:
    """(radii, positions, plan, metadata, provenance line) of a config: the native engine's initial powder."""
    radii, positions = generate_powder(cfg, np.random.default_rng(cfg.seed))
    plan = plan_from_config(cfg, radii, time_step(cfg, radii))
    metadata = run_metadata(cfg, radii)
    provenance = f"powderbed {metadata['powderbed_version']}, seed {cfg.seed}, {len(radii)} particles."
    return radii, positions, plan, metadata, provenance


def _write_inputs(cfg: ScenarioConfig, run: RunDir, radii: np.ndarray, positions: np.ndarray,
                  plan: SpreadingPlan, provenance: str) -> None:
    run_dir = run.path
    run.start(cfg)
    run.record(DATA_FILE, DECK_FILE, *LAMMPS_OUTPUTS, patterns=(SNAPSHOT_DUMP,))
    lo, hi = plan.box()
    write_sphere_data(run_dir / DATA_FILE, positions, radii, plan.material.density, lo, hi,
                      title=f"powderbed initial powder, {provenance}", types=plan.classes.type_of(radii),
                      n_types=plan.classes.n)
    write_text(run_dir / DECK_FILE, build_deck(plan, provenance=provenance))


def prepare_lammps_run(cfg: ScenarioConfig, run_dir: str | os.PathLike, force: bool = False) -> Path:
    """Write config.toml, lammps/initial.data and lammps/in.spreading without running; return the deck path.

    For a cluster: copy run_dir there, run `mpirun -n N lmp -in lammps/in.spreading -log lammps/log.lammps`
    inside it, copy it back and call import_lammps_run(run_dir).
    """
    run = RunDir(run_dir, "lammps")
    run.prepare(resume=False, force=force)
    radii, positions, plan, _, provenance = _scenario(cfg)
    _write_inputs(cfg, run, radii, positions, plan, provenance)
    return run.path / DECK_FILE


def import_lammps_run(run_dir: str | os.PathLike) -> dict:
    """Convert a LAMMPS run of a prepared deck made elsewhere into log.csv, final.h5 and summary.json.

    Reads run_dir/config.toml, the LAMMPS log (lammps/log.lammps or log.lammps) and
    lammps/final.lammpstrj; returns the summary.
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.toml").exists():
        raise RunDirError(f"{run_dir} holds no prepared LAMMPS run (no config.toml); see prepare_lammps_run")
    logs = [path for path in (run_dir / "lammps" / "log.lammps", run_dir / "log.lammps") if path.exists()]
    if not logs or not (run_dir / FINAL_DUMP).exists():
        missing = FINAL_DUMP if logs else "lammps/log.lammps"
        raise RunDirError(f"{run_dir / missing} is missing: copy the finished LAMMPS run's files back into "
                          f"{run_dir} (run LAMMPS with -log lammps/log.lammps from inside it)")
    cfg = load_config(run_dir / "config.toml")
    radii, _, plan, metadata, _ = _scenario(cfg)
    result = LammpsResult(log_file=logs[0])
    run = RunDir(run_dir, "lammps")
    run.record(LOG)
    monitor = _ThermoMonitor(plan, len(radii), run_dir / LOG, None, None, live=False)
    try:
        with logs[0].open() as log:
            for raw in log:
                line = raw.rstrip("\n")
                result.scan(line)
                monitor(line)
    finally:
        monitor.close()
    wall = result.total_wall_s if math.isfinite(result.total_wall_s) else sum(result.loop_times_s)
    return _finish(cfg, plan, run, metadata, wall, monitor, result.version, result.ranks)


def run_spreading_lammps(cfg: ScenarioConfig | None, run_dir: str | os.PathLike, ranks: int = 1,
                         resume: bool = False, force: bool = False,
                         progress: Callable[[dict], None] | None = None) -> dict:
    """Run the spreading scenario on LAMMPS with `ranks` MPI ranks; return the summary (also summary.json).

    The run directory follows the native contract (config.toml, log.csv, final.h5, final.vtu,
    summary.json) plus lammps/: initial.data, in.spreading (the deck to take to a cluster),
    restart.a/.b (checkpoints while running), log.lammps, final.lammpstrj.
    `resume=True` continues from the newest restart file with the stored config (`cfg` may be
    None); `force=True` overwrites a finished or unfinished run. `progress(dict)` receives
    phase, step, end_step, time_s, end_time_s, blade_x_m, n_particles, removed,
    kinetic_energy_J, steps_per_s and eta_s at every log interval. Ctrl-C stops the ranks and
    raises RunInterrupted naming the newest restart file (if one was written yet).
    """
    if ranks < 1:
        raise ValueError(f"ranks must be a positive number of MPI ranks, got {ranks}")
    runtime = find_runtime()
    run = RunDir(run_dir, "lammps")
    run_dir = run.path
    action = run.prepare(resume, force)
    if action == "finished":
        return run.summary()
    cfg = run.config_for_run(cfg, action, "run_spreading_lammps")

    radii, positions, plan, metadata, provenance = _scenario(cfg)
    require_packages(required_packages(plan.material), runtime)
    checkpoint = latest_restart(runtime, run_dir) if action == "resume" else None
    if checkpoint is None:
        _write_inputs(cfg, run, radii, positions, plan, provenance)
        deck = DECK_FILE
    else:
        restart_file, step = checkpoint
        write_text(run_dir / RESUME_DECK_FILE, build_deck(plan, restart_file=restart_file, restart_step=step,
                                                          provenance=provenance))
        deck = RESUME_DECK_FILE

    run.record(LOG)
    monitor = _ThermoMonitor(plan, len(radii), run_dir / LOG, checkpoint[1] if checkpoint else None,
                             progress)
    try:
        result = run_lammps(deck, ranks=ranks, cwd=run_dir, log_file="lammps/log.lammps", on_line=monitor,
                            runtime=runtime)
    except KeyboardInterrupt:
        newest = latest_restart(runtime, run_dir)
        if newest is None:
            raise
        raise RunInterrupted(run_dir / newest[0]) from None
    finally:
        monitor.close()
    wall = monitor.wall_before + time.perf_counter() - monitor.started
    return _finish(cfg, plan, run, metadata, wall, monitor, result.version, ranks)


def _final_balance(cfg: ScenarioConfig, plan: SpreadingPlan, frame: ParticleFrame, psd_sample: dict):
    """The mass balance of the final state (powderbed.scenarios.mass_balance).

    LAMMPS deletes particles only past x = L (fix evaporate), so every particle missing from the
    final dump left there; particles behind x = 0 or below the substrate are still in the dump
    (``frame`` read with ``keep_removed``) and are classified by the native engine's removal bounds.  (Over time the balance is not in
    log.csv: that needs per-region atom counts in the thermo output.)
    """
    held_volume = float(np.sum(4.0 / 3.0 * np.pi * frame.radii**3))
    deleted = [psd_sample["count"] - len(frame), psd_sample["solid_volume_mm3"] * 1e-9 - held_volume]
    return mass_balance(frame.positions, frame.radii, plan.blade_front(plan.end_step * plan.dt), plan.blade_thickness,
                        *removal_bounds(cfg, 0.5e-6 * psd_sample["d_max_um"]), {"x_max": deleted})


def _finish(cfg: ScenarioConfig, plan: SpreadingPlan, run: RunDir, metadata: dict, wall: float,
            monitor: _ThermoMonitor, version: str, ranks: int) -> dict:
    run_dir = run.path
    held = read_lammps_dump(run_dir / FINAL_DUMP, plan, keep_removed=True)
    balance = _final_balance(cfg, plan, held, metadata["psd_sample"])
    frame = without_removed(held, plan)
    n_initial = metadata["psd_sample"]["count"]
    engine = {
        "engine": "lammps", "lammps_version": version, "ranks": ranks,
        "lammps_damping_classes_edges_m": list(plan.classes.edges),
        "lammps_damping_wall_groups": [list(group) for group in plan.classes.wall_groups],
    }
    frame.metadata = {**metadata, **engine, "step": plan.end_step, "dt_s": plan.dt,
                      "removed_count": n_initial - len(frame)}
    run.record(FINAL, *([FINAL_VTK] if cfg.output.vtk else []))
    write_frame(frame, run_dir / FINAL)
    if cfg.output.vtk:
        from powderbed.io.vtk import write as write_vtu
        write_vtu(frame, run_dir / FINAL_VTK)
    if plan.snapshot_every:
        _convert_snapshots(run, plan, frame.metadata)
    summary = run_summary(cfg, metadata, n_particles=len(frame), removed=n_initial - len(frame), steps=plan.end_step,
                          dt=plan.dt, wall_s=wall, particle_steps=monitor.particle_steps(),
                          blade_x_m=plan.blade_front(plan.end_step * plan.dt), threads=ranks,
                          files={"lammps_deck": DECK_FILE, "lammps_log": "lammps/log.lammps"},
                          mass_balance=balance.to_dict(), **engine)
    return run.write_summary(summary)
