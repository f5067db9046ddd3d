"""The blade-spreading scenario of SPEC.md 3, from a validated config to a deposited layer on disk.

Phases, in simulated time: *deposition* (particles placed at rest without overlap settle
under gravity in front of the resting blade), *spreading* (the blade moves at v_T from its
start until its front face reaches x = L), *relaxation* (the blade carries on past the end
until ``phases.end_time_s``).  The substrate spans 0 <= x <= L: particles whose centre leaves it
(past x = L, or behind x = 0 through the gap under the resting blade) or falls below it are
removed and counted.  All event times are converted once to step numbers, so the schedule depends only
on the step counter: that is what makes a resumed run bit-identical to an uninterrupted one.

``run_dir`` receives ``manifest.json`` and ``config.toml`` (first), ``log.csv`` (one row per
log interval), ``checkpoint.h5`` (while running, every ``checkpoint_interval_wall_s``; on
Ctrl-C or SIGTERM), ``snapshots/`` (optional), ``final.h5``, ``final.vtu`` and ``summary.json``
(last: its presence marks a finished run); :mod:`powderbed.scenarios.rundir` owns that layout.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from powderbed import __version__
from powderbed.config import ScenarioConfig
from powderbed.provenance import provenance
from powderbed.psd import sample_solid_volume, summarize
from powderbed.scenarios.checkpoint import read_checkpoint, write_checkpoint
from powderbed.scenarios.generation import place_without_overlap
from powderbed.scenarios.mass_balance import LOG_COLUMNS as BALANCE_COLUMNS, mass_balance
from powderbed.scenarios.rundir import (FINAL, FINAL_VTK, LOG, SNAPSHOTS, RunDir, RunDirError,  # noqa: F401
                                        RunLog, run_summary)

PHASES = ("deposition", "spreading", "relaxation")
LOG_COLUMNS = ("step", "time_s", "phase", "blade_x_mm", "n_particles", "removed", "kinetic_energy_J",
               "wall_s", "steps_per_s") + BALANCE_COLUMNS
#: steps between progress callbacks (and Ctrl-C / checkpoint checks)
PROGRESS_EVERY_STEPS = 500


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM stopped the run after writing a checkpoint.

    ``checkpoint``: its path; ``signum``: the signal (a command exits with 128 + signum).
    """

    def __init__(self, checkpoint: Path, signum: int = signal.SIGINT):
        super().__init__(f"interrupted; checkpoint written to {checkpoint}")
        self.checkpoint = checkpoint
        self.signum = int(signum)


@dataclass(frozen=True)
class Schedule:
    """Event step numbers of a run (steps of ``dt`` seconds)."""

    dt: float
    deposition_end: int
    spreading_end: int
    end: int
    log_every: int
    snapshot_every: int  # 0: no snapshots
    blade_start_x: float  # m
    blade_velocity: float  # m/s

    @classmethod
    def from_config(cls, cfg: ScenarioConfig, dt: float) -> "Schedule":
        snapshot = cfg.output.snapshot_interval_s
        return cls(
            dt=dt,
            deposition_end=round(cfg.phases.deposition_s / dt),
            spreading_end=round(cfg.spreading_end_s() / dt),
            end=round(cfg.phases.end_time_s / dt),
            log_every=max(1, round(cfg.output.log_interval_s / dt)),
            snapshot_every=max(1, round(snapshot / dt)) if snapshot > 0 else 0,
            blade_start_x=cfg.geometry.blade_start_x_mm * 1e-3,
            blade_velocity=cfg.phases.blade_velocity_mm_s * 1e-3,
        )

    def phase(self, step: int) -> str:
        """Phase in which the state after ``step`` steps was reached (step 0: deposition)."""
        if step <= self.deposition_end:
            return "deposition"
        return "spreading" if step <= self.spreading_end else "relaxation"

    def blade_x(self, step: int) -> float:
        """x of the blade's front face after ``step`` steps (m)."""
        return self.blade_start_x + self.blade_velocity * self.dt * max(0, step - self.deposition_end)

    def next_event(self, step: int) -> int:
        """First step after ``step`` at which the scenario acts (phase change, log row, snapshot, end)."""
        candidates = [self.end, (step // self.log_every + 1) * self.log_every]
        if self.snapshot_every:
            candidates.append((step // self.snapshot_every + 1) * self.snapshot_every)
        candidates += [s for s in (self.deposition_end, self.spreading_end) if s > step]
        return min(candidates)


def time_step(cfg: ScenarioConfig, radii: np.ndarray) -> float:
    """dt_s, or rayleigh_fraction x Rayleigh time of the smallest generated particle (s)."""
    if cfg.numerics.dt_s is not None:
        return cfg.numerics.dt_s
    return cfg.numerics.rayleigh_fraction * cfg.material.to_material().rayleigh_time(float(radii.min()))


def generate_powder(cfg: ScenarioConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Radii (N,) and non-overlapping centres (N, 3) of the initial powder (m), from the seeded ``rng``."""
    diameters = sample_solid_volume(cfg.powder.psd.distribution(), cfg.powder.solid_volume_mm3 * 1e-9, rng)
    x0, x1 = (v * 1e-3 for v in cfg.powder.region_x_mm)
    lo = (x0, 0.0, 0.0)
    hi = (x1, cfg.geometry.width_mm * 1e-3, cfg.region_height_m())
    return 0.5 * diameters, place_without_overlap(0.5 * diameters, lo, hi, rng)


def build_simulation(cfg: ScenarioConfig, rng: np.random.Generator):
    """A fresh engine :class:`Simulation` of the scenario at t = 0, with its wall handles."""
    radii, positions = generate_powder(cfg, rng)
    return simulation_at(cfg, radii, positions, time_step(cfg, radii))


def simulation_at(cfg: ScenarioConfig, radii: np.ndarray, positions: np.ndarray, dt: float, time_s: float = 0.0,
                  velocities=None, angular_velocities=None, removal_r_max: float | None = None):
    """The scenario's :class:`Simulation` holding the given particles (m, m/s, rad/s) at simulated
    time ``time_s`` (s), the blade where and as the schedule has it then, and the blade's wall
    handle. ``removal_r_max``: R_max of the initial powder (m) for the removal bounds (default:
    of ``radii``). At t = 0 this is the start of a run (:func:`build_simulation`); later times
    serve benchmarks that start from a snapshot."""
    from powderbed.engine import BladeWall, PlaneWall, Simulation

    g, ph = cfg.geometry, cfg.phases
    started = time_s > 0 and time_s >= ph.deposition_s  # at t = 0 the run itself starts the blade
    material = cfg.material.to_material()
    if cfg.preparation.cohesionless_deposition and not started:
        material = material.with_surface_energy(0.0)
    sim = Simulation(material, box_lo=(0.0, 0.0, 0.0), box_hi=(g.length_mm * 1e-3, g.width_mm * 1e-3,
                                                                  cfg.domain_height_m()),
                     periodic=(False, True, False), dt=dt,
                     gravity=(0.0, 0.0, -cfg.material.gravity_m_s2), threads=cfg.numerics.threads,
                     skin=cfg.numerics.skin_um * 1e-6 if cfg.numerics.skin_um is not None else None,
                     max_overlap_fraction=cfg.numerics.max_overlap_fraction)
    sim.add_particles(positions, radii, velocities, angular_velocities)
    sim.add_wall(PlaneWall(z=0.0, cohesion=g.substrate_cohesion))
    speed = ph.blade_velocity_mm_s * 1e-3
    x_front = g.blade_start_x_mm * 1e-3 + (speed * (time_s - ph.deposition_s) if started else 0.0)
    blade = sim.add_wall(BladeWall(x_front=x_front, z_bottom=g.gap_um * 1e-6, thickness=g.blade_thickness_mm * 1e-3,
                                   velocity=speed if started else 0.0, cohesion=g.blade_cohesion))
    # the substrate spans [0, L]: powder that leaves it at either end (behind the blade through the gap
    # during deposition, or past x = L) falls off and is removed
    lo, hi = removal_bounds(cfg, float(radii.max()) if removal_r_max is None else removal_r_max)
    sim.set_removal(x_min=lo[0], x_max=hi[0], z_min=lo[2])
    if time_s > 0:
        sim.time = time_s
    return sim, blade


def removal_bounds(cfg: ScenarioConfig, r_max: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) removal bounds (m) of the scenario: x in [0, L], z above -2 R_max of the initial powder."""
    return (np.array([0.0, -np.inf, -2.0 * r_max]),
            np.array([cfg.geometry.length_mm * 1e-3, np.inf, np.inf]))


def powder_balance(sim, blade: int, bounds: tuple[np.ndarray, np.ndarray]):
    """The :class:`~powderbed.scenarios.mass_balance.MassBalance` of the engine's current state."""
    wall = sim.walls[blade]
    return mass_balance(sim.positions, sim.radii, wall.x_front, wall.thickness, *bounds, sim.removed_by_bound)


class _InterruptFlag:
    """Turns SIGINT and SIGTERM (what batch schedulers send before a kill) into a flag checked
    between steps (only from the main thread); ``signum`` is the signal received."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.raised = False
        self.signum = signal.SIGINT
        self._previous: dict = {}

    def __enter__(self) -> "_InterruptFlag":
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def _handle(self, signum, frame) -> None:
        self.raised = True
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for s, previous in self._previous.items():
            signal.signal(s, previous)


def run_metadata(cfg: ScenarioConfig, radii: np.ndarray | None = None) -> dict:
    """Provenance stored with every output: parameters, seed, version, Bond number with its d_ref, and
    the source commit, library versions and machine (``provenance.provenance``) at the run's start."""
    d_ref = cfg.powder.psd.bond_reference_diameter()
    bo = cfg.bond_number(reference_diameter_m=d_ref)
    meta = {
        "powderbed_version": __version__,
        "scenario": "spreading",
        "seed": cfg.seed,
        "config": cfg.to_dict(),
        "bond_number": bo,
        "bond_reference_diameter_um": d_ref * 1e6,
        "bond_reference": cfg.powder.psd.bond_reference,
        "gap_um": cfg.geometry.gap_um,
        "provenance": provenance(),
    }
    if radii is not None:
        meta["psd_sample"] = summarize(2.0 * radii).to_dict()
    return meta


def run_spreading(cfg: ScenarioConfig | None, run_dir: str | os.PathLike, resume: bool = False, force: bool = False,
                  progress: Callable[[dict], None] | None = None) -> dict:
    """Run the spreading scenario into ``run_dir``; return the summary (also in ``summary.json``).

    ``resume=True`` continues from ``run_dir/checkpoint.h5`` (or restarts a run killed before
    its first checkpoint) with the config stored in ``run_dir`` (``cfg`` may then be None; if
    given it must equal the stored one).  ``force=True`` overwrites a finished or unfinished
    run.  ``progress(dict)`` is called every few hundred steps with phase, time_s, end_time_s,
    blade_x_m, n_particles, removed, kinetic_energy_J, steps_per_s and eta_s.
    Ctrl-C or SIGTERM writes a checkpoint and raises :class:`RunInterrupted`.
    """
    from powderbed.engine import Simulation

    run = RunDir(run_dir, "native")
    run_dir = run.path
    action = run.prepare(resume, force)
    if action == "finished":
        return run.summary()
    cfg = run.config_for_run(cfg, action, "run_spreading")

    checkpoint_path, = run.checkpoints
    if action == "resume" and checkpoint_path.exists():
        saved = read_checkpoint(checkpoint_path)
        sim = Simulation.from_state(saved["engine"], threads=cfg.numerics.threads)
        blade = int(saved["blade_wall"])
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = json.loads(saved["rng_state"])
        wall_before = float(saved["wall_time_s"])
        resume_step = int(sim.step_count)
        metadata = json.loads(saved["metadata"])
    else:
        rng = np.random.default_rng(cfg.seed)
        sim, blade = build_simulation(cfg, rng)  # before anything is written: a config it refuses leaves no run
        run.start(cfg)
        run.record(checkpoint_path.name)
        wall_before = 0.0
        resume_step = None
        metadata = run_metadata(cfg, sim.radii)

    schedule = Schedule.from_config(cfg, sim.dt)
    bounds = removal_bounds(cfg, 0.5e-6 * metadata["psd_sample"]["d_max_um"])
    run.record(LOG)
    log = RunLog(run_dir / LOG, resume_step if resume_step is not None else -1, LOG_COLUMNS)
    series = None
    if schedule.snapshot_every:
        run.record_folder(SNAPSHOTS)
        if cfg.output.vtk and cfg.output.snapshot_vtk:
            run.record(f"{SNAPSHOTS}/particles.pvd")
            from powderbed.io.vtk import ParticleSeries
            series = ParticleSeries(run_dir / "snapshots", "particles")

    def checkpoint() -> Path:
        return write_checkpoint(checkpoint_path, {
            "engine": sim.get_state(),
            "blade_wall": blade,
            "rng_state": json.dumps(rng.bit_generator.state),
            "wall_time_s": wall_before + (time.perf_counter() - session_start),
            "metadata": json.dumps(metadata),
            "powderbed_version": __version__,
        })

    gamma = cfg.material.surface_energy_mJ_m2 * 1e-3
    session_start = time.perf_counter()
    last_checkpoint = session_start
    rate = _Rate(sim.step_count)

    def status() -> dict:
        steps_per_s = rate.update(sim.step_count)
        remaining = schedule.end - sim.step_count
        return {
            "phase": schedule.phase(sim.step_count), "step": sim.step_count, "end_step": schedule.end,
            "time_s": sim.step_count * sim.dt, "end_time_s": schedule.end * sim.dt,
            "blade_x_m": schedule.blade_x(sim.step_count), "n_particles": sim.n_particles, "removed": sim.removed_count,
            "kinetic_energy_J": sim.kinetic_energy(), "steps_per_s": steps_per_s,
            "eta_s": remaining / steps_per_s if steps_per_s > 0 else math.nan,
        }

    with _InterruptFlag() as interrupt:
        def on_progress(_sim) -> bool:
            if progress is not None:
                progress(status())
            return interrupt.raised or time.perf_counter() - last_checkpoint >= cfg.output.checkpoint_interval_wall_s

        def start_blade() -> None:
            sim.set_wall_velocity(blade, cfg.phases.blade_velocity_mm_s * 1e-3)
            if cfg.preparation.cohesionless_deposition:
                sim.set_surface_energy(gamma)

        if sim.step_count == 0:
            _log_row(log, sim, schedule, session_start, wall_before, rate, powder_balance(sim, blade, bounds))
            if schedule.snapshot_every:
                _write_snapshot(sim, run, 0, metadata, series)
            if schedule.deposition_end == 0:
                start_blade()
        while sim.step_count < schedule.end:
            target = schedule.next_event(sim.step_count)
            sim.step(target - sim.step_count, callback=on_progress, callback_every=PROGRESS_EVERY_STEPS)
            if sim.step_count < target:  # stopped by the callback: checkpoint due or Ctrl-C
                path = checkpoint()
                last_checkpoint = time.perf_counter()
                if interrupt.raised:
                    raise RunInterrupted(path, interrupt.signum)
                continue
            step = sim.step_count
            if step == schedule.deposition_end:
                start_blade()
            if step % schedule.log_every == 0 or step == schedule.end:
                _log_row(log, sim, schedule, session_start, wall_before, rate, powder_balance(sim, blade, bounds))
            if schedule.snapshot_every and step % schedule.snapshot_every == 0:
                _write_snapshot(sim, run, step // schedule.snapshot_every, metadata, series)
            if progress is not None:
                progress(status())

    wall = wall_before + time.perf_counter() - session_start
    return _finish(cfg, sim, run, metadata, wall, schedule, powder_balance(sim, blade, bounds))


class _Rate:
    """Steps per wall second over the recent past."""

    def __init__(self, step: int):
        self.step, self.time, self.value = step, time.perf_counter(), math.nan

    def update(self, step: int) -> float:
        now = time.perf_counter()
        if step > self.step and now - self.time > 0.5:
            self.value = (step - self.step) / (now - self.time)
            self.step, self.time = step, now
        return self.value


def _log_row(log: RunLog, sim, schedule: Schedule, session_start: float, wall_before: float, rate: _Rate,
             balance) -> None:
    log.append({
        "step": sim.step_count, "time_s": repr(sim.step_count * sim.dt), "phase": schedule.phase(sim.step_count),
        "blade_x_mm": repr(schedule.blade_x(sim.step_count) * 1e3), "n_particles": sim.n_particles,
        "removed": sim.removed_count, "kinetic_energy_J": repr(sim.kinetic_energy()),
        "wall_s": f"{wall_before + time.perf_counter() - session_start:.3f}",
        "steps_per_s": f"{rate.update(sim.step_count):.1f}",
        **balance.log_fields(),
    })


def _frame(sim, metadata: dict):
    frame = sim.to_frame()
    frame.metadata = {**metadata, **frame.metadata, "step": sim.step_count, "dt_s": sim.dt,
                      "removed_count": sim.removed_count}
    return frame


def _write_snapshot(sim, run: RunDir, index: int, metadata: dict, series) -> None:
    from powderbed.io import write_frame

    frame = _frame(sim, metadata)
    name = f"{SNAPSHOTS}/snapshot_{index:06d}.h5"
    run.record(name, *([series.snapshot_path(index).relative_to(run.path).as_posix()] if series is not None else []))
    write_frame(frame, run.path / name)
    if series is not None:
        series.add(frame, index)


def _finish(cfg: ScenarioConfig, sim, run: RunDir, metadata: dict, wall: float, schedule: Schedule,
            balance) -> dict:
    from powderbed.io import write_frame

    run_dir = run.path
    frame = _frame(sim, metadata)
    run.record(FINAL, *([FINAL_VTK] if cfg.output.vtk else []))
    write_frame(frame, run_dir / FINAL)
    if cfg.output.vtk:
        from powderbed.io.vtk import write as write_vtu
        write_vtu(frame, run_dir / FINAL_VTK)
    summary = run_summary(cfg, metadata, n_particles=sim.n_particles, removed=sim.removed_count,
                          steps=sim.step_count, dt=sim.dt, wall_s=wall, particle_steps=_particle_steps(run_dir / LOG),
                          blade_x_m=schedule.blade_x(sim.step_count),
                          threads=sim.threads_for(metadata["psd_sample"]["count"]),
                          mass_balance=balance.to_dict(), threads_final=sim.threads)
    return run.write_summary(summary)


def _particle_steps(log_path: Path) -> float:
    """Particle-steps of the whole run: trapezoidal sum of the particle count over log.csv's steps."""
    with log_path.open(newline="") as f:
        rows = [(int(r["step"]), int(r["n_particles"])) for r in csv.DictReader(f)]
    steps = np.array([r[0] for r in rows], dtype=np.float64)
    counts = np.array([r[1] for r in rows], dtype=np.float64)
    return float(np.sum(np.diff(steps) * 0.5 * (counts[1:] + counts[:-1])))
