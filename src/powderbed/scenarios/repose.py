"""The angle-of-repose scenario: a quasi-2D heap released from a slot by two gates, then its flank angle.

Geometry (docs/calibration.md): the domain is periodic in y (``geometry.width_mm``, a few
particle diameters: a quasi-2D slice), the substrate z = 0 spans ``geometry.length_mm`` along
x, and two gates (engine ``BladeWall`` plates reaching down to the substrate) enclose a slot
of ``geometry.column_width_mm`` at its centre.  Phases, in simulated time: *settling* (the
powder, placed at rest without overlap in the slot, settles under gravity for
``phases.settle_s``), *release* (both gates move outwards at ``phases.gate_velocity_mm_s``
until each has travelled ``phases.gate_travel_mm``: the quasi-2D counterpart of lifting a
cylinder), *rest* (the gates stand; the run ends at the first log row at which the
``phases.rest_quantile`` quantile of the particle speeds is below ``phases.rest_speed_mm_s``,
or at ``phases.max_time_s``).  Particles whose centre leaves the substrate (either end) or
falls below it are removed and counted.  The angle is then fitted to the heap's two flanks
(:mod:`powderbed.analysis.repose`).

Why this geometry: a cylinder wall does not exist in the engine, and a quasi-2D heap gives
a profile h(x) with two flanks of ~10 bins each from a few hundred particles, where a 3-D
cone of the same count would be only a few particles high.

The run directory is :class:`powderbed.scenarios.rundir.RunDir`'s (manifest, --force,
--resume); it receives ``config.toml``, ``log.csv``, ``checkpoint.h5`` (while running),
``final.h5``, ``final.vtu``, ``profile.csv``, ``profile.png`` and ``summary.json`` (last).
Event times are step numbers and the rest test runs only at log rows, so a resumed run is
bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import json
import math
import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pydantic import Field, ValidationError, model_validator

from powderbed import __version__
from powderbed.atomic import write_bytes
from powderbed.config import (ConfigError, Interval, MaterialConfig, NumericsConfig, PSDConfig, _emit_section,
                              _KeyError, _Section, apply_dotted_updates)
from powderbed.errors import format_validation_error
from powderbed.provenance import provenance
from powderbed.psd import sample_solid_volume, summarize
from powderbed.scenarios.checkpoint import read_checkpoint, write_checkpoint
from powderbed.scenarios.generation import place_without_overlap
from powderbed.scenarios.rundir import CONFIG, FINAL, FINAL_VTK, LOG, RunDir, RunLog
from powderbed.scenarios.spreading import RunInterrupted, _InterruptFlag, _Rate, time_step

PROFILE_CSV = "profile.csv"
PROFILE_PNG = "profile.png"
LOG_COLUMNS = ("step", "time_s", "phase", "gate_offset_mm", "n_particles", "removed", "kinetic_energy_J",
               "translational_kinetic_energy_J", "speed_quantile_mm_s", "wall_s", "steps_per_s")
#: steps between progress callbacks (and Ctrl-C / checkpoint checks)
PROGRESS_EVERY_STEPS = 500


# ---- configuration ------------------------------------------------------------
def _repose_psd() -> PSDConfig:
    # SPEC.md 1 percentiles, truncated at 20 um instead of 12 um: 3 % of the particles by
    # number go, and the default dt (set by the smallest particle) grows 1.7-fold
    return PSDConfig(min_um=20.0)


class ReposePowderConfig(_Section):
    """[powder]: how much powder fills the slot."""

    solid_volume_mm3: float = Field(
        0.02, gt=0, le=10, description="total solid volume of the powder (mm^3); 0.02 gives ~500 particles")
    insertion_packing_fraction: float = Field(
        0.30, gt=0, le=0.35, description="solid fraction of the slot region the particles are placed in (-)")
    psd: PSDConfig = Field(default_factory=_repose_psd)


class ReposeGeometryConfig(_Section):
    """[geometry]: substrate, slot and gates; periodic in y."""

    length_mm: float = Field(
        3.0, gt=0, le=1e3, description="substrate length along x (mm); particles beyond its ends are removed")
    width_mm: float = Field(0.2, gt=0, le=1e2, description="periodic width W along y (mm): a quasi-2D slice")
    column_width_mm: float = Field(0.4, gt=0, le=1e2, description="width of the slot between the gates (mm)")
    gate_thickness_mm: float = Field(0.1, gt=0, le=1e2, description="thickness of each gate plate along x (mm)")
    substrate_cohesion: bool = Field(True, description="JKR and van der Waals between particles and the substrate")
    gate_cohesion: bool = Field(False, description="JKR and van der Waals between particles and the gates")


class ReposePhasesConfig(_Section):
    """[phases]: settling in the slot, release by the gates, coming to rest."""

    settle_s: float = Field(0.02, gt=0, le=100, description="settling time in the closed slot (s)")
    gate_velocity_mm_s: float = Field(
        20.0, gt=0, le=1e5, description="speed of each gate moving outwards (mm/s); the angle depends on it")
    gate_travel_mm: float = Field(
        1.4, gt=0, le=1e3,
        description="distance each gate moves before it stops (mm); 1.4 takes both off the 3 mm substrate")
    rest_speed_mm_s: float = Field(
        1.0, gt=0, le=1e4, description="the heap is at rest when the rest_quantile speed is below this (mm/s)")
    rest_quantile: float = Field(
        0.95, gt=0, le=1.0,
        description="quantile of the particle speeds tested (-); below 1 so that a few particles rolling "
                    "away on the substrate do not hold the run")
    max_time_s: float = Field(0.2, gt=0, le=1e3, description="end of the run if the heap is not at rest (s)")


class ReposeFitConfig(_Section):
    """[fit]: the surface profile and the flank fits (docs/calibration.md)."""

    bin_um: float = Field(40.0, gt=0, le=1e4, description="width of the x bins of the surface profile h(x) (um)")
    flank_range: Interval = Field(
        (0.2, 0.8), description="fractions of the heap height H between which each flank is fitted [low, high] (-)")
    min_points: int = Field(4, ge=3, le=1000, description="fewest bins a flank fit needs; fewer give NaN (-)")
    min_height_d50: float = Field(
        4.0, ge=0, le=1e3,
        description="lowest heap height that gets an angle, in median diameters of the sample (-); lower: no heap")

    @model_validator(mode="after")
    def _range(self) -> "ReposeFitConfig":
        lo, hi = self.flank_range
        if not 0.0 <= lo < hi <= 1.0:
            raise _KeyError("fit.flank_range", f"[{lo}, {hi}] must satisfy 0 <= low < high <= 1")
        return self


class ReposeOutputConfig(_Section):
    """[output]: what the run writes and how often."""

    log_interval_s: float = Field(
        0.002, gt=0, le=10, description="simulated time between rows of log.csv and rest tests (s)")
    checkpoint_interval_wall_s: float = Field(300.0, gt=0, description="wall-clock time between checkpoints (s)")
    vtk: bool = Field(True, description="also write final.vtu for ParaView")


def _grid(values: list[float], key: str, upper: float) -> list[float]:
    if not values:
        raise _KeyError(key, "must list at least one value")
    if len(set(values)) != len(values):
        raise _KeyError(key, f"lists a value twice: {values}")
    if any(not 0 <= v <= upper for v in values):
        raise _KeyError(key, f"values must lie in [0, {upper:g}], got {values}")
    return values


class ReposeSweepConfig(_Section):
    """[sweep]: the calibration grid of `powderbed repose --sweep` (every combination is one run)."""

    friction: list[float] = Field([0.1, 0.5], description="sliding friction coefficients mu (-)")
    rolling_friction: list[float] = Field([0.0, 0.1, 0.3], description="rolling friction coefficients mu_r (-)")
    surface_energy_mJ_m2: list[float] = Field([0.0, 0.02], description="surface energies gamma (mJ/m^2)")

    @model_validator(mode="after")
    def _values(self) -> "ReposeSweepConfig":
        _grid(self.friction, "sweep.friction", 10.0)
        _grid(self.rolling_friction, "sweep.rolling_friction", 10.0)
        _grid(self.surface_energy_mJ_m2, "sweep.surface_energy_mJ_m2", 100.0)
        return self


class ReposeConfig(_Section):
    """An angle-of-repose run; the defaults are a ~500-particle heap of the SPEC.md 1 material."""

    seed: int = Field(1, ge=0, lt=2**63, description="random seed: particle sizes and initial positions")
    material: MaterialConfig = Field(default_factory=MaterialConfig)
    powder: ReposePowderConfig = Field(default_factory=ReposePowderConfig)
    geometry: ReposeGeometryConfig = Field(default_factory=ReposeGeometryConfig)
    phases: ReposePhasesConfig = Field(default_factory=ReposePhasesConfig)
    numerics: NumericsConfig = Field(default_factory=NumericsConfig)
    fit: ReposeFitConfig = Field(default_factory=ReposeFitConfig)
    output: ReposeOutputConfig = Field(default_factory=ReposeOutputConfig)
    sweep: ReposeSweepConfig = Field(default_factory=ReposeSweepConfig)

    @model_validator(mode="after")
    def _check_consistency(self) -> "ReposeConfig":
        g, ph = self.geometry, self.phases
        d_max_mm = self.powder.psd.largest_diameter() * 1e3
        if g.width_mm < 2 * d_max_mm:
            raise _KeyError("geometry.width_mm", f"the periodic width ({g.width_mm:g} mm) must hold two of the "
                            f"largest particles: allowed >= {2 * d_max_mm:g}")
        if g.column_width_mm < 2 * d_max_mm:
            raise _KeyError("geometry.column_width_mm", f"the slot ({g.column_width_mm:g} mm) must hold two of the "
                            f"largest particles: allowed >= {2 * d_max_mm:g}")
        if g.column_width_mm >= g.length_mm:
            raise _KeyError("geometry.column_width_mm", f"the slot ({g.column_width_mm:g} mm) must be narrower than "
                            f"the substrate: allowed < geometry.length_mm = {g.length_mm:g}")
        if self.fit.bin_um * 1e-3 * 4 > g.length_mm:
            raise _KeyError("fit.bin_um", f"{self.fit.bin_um:g} um leaves fewer than 4 bins on the "
                            f"{g.length_mm:g} mm substrate: allowed <= {g.length_mm * 250:g}")
        if not ph.max_time_s > self.release_end_s():
            raise _KeyError("phases.max_time_s", f"{ph.max_time_s:g} s ends before the gates stop (settle_s + "
                            f"gate_travel_mm / gate_velocity_mm_s = {self.release_end_s():g} s): allowed > "
                            f"{self.release_end_s():g}")
        from powderbed.engine.laws import largest_stable_time_step
        r_min = 0.5 * self.powder.psd.smallest_diameter()
        limit = largest_stable_time_step(self.material.to_material(), r_min, self.numerics.max_overlap_fraction)
        dt = self.numerics.dt_s if self.numerics.dt_s is not None else (
            self.numerics.rayleigh_fraction * self.material.to_material().rayleigh_time(r_min))
        if dt > limit:
            key = "numerics.dt_s" if self.numerics.dt_s is not None else "numerics.rayleigh_fraction"
            raise _KeyError(key, f"gives dt = {dt:.3g} s, too large to integrate the contacts of the smallest "
                            f"particle stably (docs/engine.md); allowed dt <= {limit:.3g} s")
        return self

    # ---- derived quantities ---------------------------------------------
    def release_end_s(self) -> float:
        """Simulated time at which the gates stop (s)."""
        return self.phases.settle_s + self.phases.gate_travel_mm / self.phases.gate_velocity_mm_s

    def column_height_m(self) -> float:
        """Height of the slot region the particles are placed in (m)."""
        p, g = self.powder, self.geometry
        area_mm2 = g.column_width_mm * g.width_mm
        return (p.solid_volume_mm3 / (p.insertion_packing_fraction * area_mm2)) * 1e-3 + p.psd.largest_diameter()

    def parameters(self) -> dict[str, Any]:
        """The calibrated parameters: mu, mu_r, gamma (mJ/m^2), twisting."""
        m = self.material
        return {"friction": m.friction, "rolling_friction": m.rolling_friction,
                "surface_energy_mJ_m2": m.surface_energy_mJ_m2, "twisting_resistance": m.twisting_resistance}

    # ---- copies and serialisation ----------------------------------------
    def with_updates(self, updates: dict[str, Any], source: str = "updates") -> "ReposeConfig":
        """Validated copy with dotted keys replaced, e.g. ``{"material.rolling_friction": 0.2}``."""
        data = self.to_dict()
        apply_dotted_updates(data, updates)
        return repose_config_from_dict(data, source=source)

    def to_dict(self) -> dict:
        """Nested dict exactly as in the TOML (units in the keys; unset keys left out)."""
        return self.model_dump(mode="json", exclude_none=True)

    def to_toml(self) -> str:
        """Complete TOML with a comment on every key; :func:`load_repose_config` reads it back equal."""
        lines = ["# powderbed angle-of-repose scenario (docs/calibration.md). Units are in the key names.",
                 "# Keys shown commented out are unset and take the behaviour described.", ""]
        _emit_section(self, [], lines)
        return "\n".join(lines).rstrip() + "\n"


def _dotted_keys(model, prefix: str = "") -> list[str]:
    keys = []
    for name, field in model.model_fields.items():
        annotation = field.annotation
        if isinstance(annotation, type) and issubclass(annotation, _Section):
            keys += _dotted_keys(annotation, prefix + name + ".")
        else:
            keys.append(prefix + name)
    return keys


def repose_config_from_dict(data: dict, source: str = "config") -> ReposeConfig:
    """Validate a nested dict (as read from TOML; missing keys take their defaults); ConfigError names the key."""
    try:
        return ReposeConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, f"invalid repose config ({source})", ReposeConfig,
                                                  cross_field_keys=tuple(_dotted_keys(ReposeConfig)))) from None
    except (TypeError, ValueError, ArithmeticError) as exc:
        raise ConfigError(f"invalid repose config ({source}): {exc}") from None


def load_repose_config(path: str | os.PathLike | None) -> ReposeConfig:
    """Read a repose TOML file (keys it leaves out take their defaults); None gives the defaults."""
    if path is None:
        return ReposeConfig()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(f"invalid repose config ({path}): not a UTF-8 text file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read repose config {path}: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid repose config ({path}): not valid TOML: {exc}") from None
    return repose_config_from_dict(data, source=str(path))


# ---- schedule ---------------------------------------------------------------
@dataclass(frozen=True)
class Schedule:
    """Event step numbers of a repose run (steps of ``dt`` seconds)."""

    dt: float
    settle_end: int
    release_end: int
    end: int
    log_every: int

    @classmethod
    def from_config(cls, cfg: ReposeConfig, dt: float) -> "Schedule":
        settle_end = round(cfg.phases.settle_s / dt)
        return cls(dt=dt, settle_end=settle_end, release_end=round(cfg.release_end_s() / dt),
                   end=round(cfg.phases.max_time_s / dt), log_every=max(1, round(cfg.output.log_interval_s / dt)))

    def phase(self, step: int) -> str:
        if step <= self.settle_end:
            return "settling"
        return "release" if step <= self.release_end else "rest"

    def next_event(self, step: int) -> int:
        candidates = [self.end, (step // self.log_every + 1) * self.log_every]
        candidates += [s for s in (self.settle_end, self.release_end) if s > step]
        return min(candidates)


# ---- the run ------------------------------------------------------------------
def slot_bounds(cfg: ReposeConfig) -> tuple[float, float]:
    """x of the slot's left and right walls at t = 0 (m); the substrate spans [0, length]."""
    centre = 0.5 * cfg.geometry.length_mm * 1e-3
    half = 0.5 * cfg.geometry.column_width_mm * 1e-3
    return centre - half, centre + half


def build_simulation(cfg: ReposeConfig, rng: np.random.Generator):
    """A fresh engine Simulation at t = 0 and the (left, right) gate wall indices."""
    from powderbed.engine import BladeWall, PlaneWall, Simulation

    g = cfg.geometry
    diameters = sample_solid_volume(cfg.powder.psd.distribution(), cfg.powder.solid_volume_mm3 * 1e-9, rng)
    radii = 0.5 * diameters
    x0, x1 = slot_bounds(cfg)
    height = cfg.column_height_m()
    positions = place_without_overlap(radii, (x0, 0.0, 0.0), (x1, g.width_mm * 1e-3, height), rng)
    sim = Simulation(cfg.material.to_material(), box_lo=(0.0, 0.0, 0.0),
                     box_hi=(g.length_mm * 1e-3, g.width_mm * 1e-3, height + 0.5e-3), periodic=(False, True, False),
                     dt=time_step(cfg, radii), gravity=(0.0, 0.0, -cfg.material.gravity_m_s2),
                     threads=cfg.numerics.threads,
                     skin=cfg.numerics.skin_um * 1e-6 if cfg.numerics.skin_um is not None else None,
                     max_overlap_fraction=cfg.numerics.max_overlap_fraction)
    sim.add_particles(positions, radii)
    sim.add_wall(PlaneWall(z=0.0, cohesion=g.substrate_cohesion))
    t = g.gate_thickness_mm * 1e-3
    # a blade plate reaching down to the substrate: the left gate meets the powder with its front
    # face (x_front), the right gate with its back face (x_front - thickness)
    left = sim.add_wall(BladeWall(x_front=x0, z_bottom=0.0, thickness=t, cohesion=g.gate_cohesion))
    right = sim.add_wall(BladeWall(x_front=x1 + t, z_bottom=0.0, thickness=t, cohesion=g.gate_cohesion))
    sim.set_removal(x_min=0.0, x_max=g.length_mm * 1e-3, z_min=-float(diameters.max()))
    return sim, (left, right)


def run_metadata(cfg: ReposeConfig, radii: np.ndarray) -> dict:
    """Provenance stored with every output: scenario, parameters, seed, version, PSD sample, and the
    source commit, library versions and machine (``provenance.provenance``)."""
    return {"powderbed_version": __version__, "scenario": "repose", "seed": cfg.seed,
            "parameters": cfg.parameters(), "config": cfg.to_dict(), "psd_sample": summarize(2.0 * radii).to_dict(),
            "provenance": provenance()}


def _speeds(sim) -> tuple[float, np.ndarray]:
    """Translational kinetic energy (J) and the particle speeds (m/s).

    The rest test uses the translation only: a particle spinning about the vertical on the
    substrate keeps its spin when twisting resistance is off, and would hold the run.
    """
    v = sim.velocities
    speed2 = np.einsum("ij,ij->i", v, v)
    return float(0.5 * np.dot(sim.masses, speed2)), np.sqrt(speed2)


def run_repose(cfg: ReposeConfig | None, run_dir: str | os.PathLike, resume: bool = False, force: bool = False,
               progress: Callable[[dict], None] | None = None) -> dict:
    """Run the angle-of-repose scenario into ``run_dir``; return the summary (also ``summary.json``).

    ``resume``, ``force`` and ``progress`` as for :func:`powderbed.scenarios.spreading.run_spreading`
    (the progress dict's ``blade_x_m`` is the right gate's offset from its start, ``wall_label`` says so).  Ctrl-C or
    SIGTERM writes a checkpoint and raises :class:`RunInterrupted`.
    """
    from powderbed.engine import Simulation

    run = RunDir(run_dir, "native")
    action = run.prepare(resume, force)
    if action == "finished":
        return run.summary()
    if action == "resume":
        stored = load_repose_config(run.path / CONFIG)
        if cfg is not None and cfg != stored:
            raise ConfigError(f"the config differs from the one stored in {run.path / CONFIG}; resume with that "
                              f"config (or none) or start afresh with --force")
        cfg = stored
    if cfg is None:
        raise ConfigError("run_repose needs a config unless it resumes a run")

    checkpoint_path, = run.checkpoints
    if action == "resume" and checkpoint_path.exists():
        saved = read_checkpoint(checkpoint_path)
        sim = Simulation.from_state(saved["engine"], threads=cfg.numerics.threads)
        gates = (int(saved["left_gate"]), int(saved["right_gate"]))
        wall_before = float(saved["wall_time_s"])
        resume_step = int(sim.step_count)
        metadata = json.loads(saved["metadata"])
    else:
        rng = np.random.default_rng(cfg.seed)
        sim, gates = build_simulation(cfg, rng)  # before anything is written: a refused config leaves no run
        run.start(cfg)
        run.record(checkpoint_path.name)
        wall_before = 0.0
        resume_step = -1
        metadata = run_metadata(cfg, sim.radii)

    schedule = Schedule.from_config(cfg, sim.dt)
    run.record(LOG)
    log = RunLog(run.path / LOG, resume_step, LOG_COLUMNS)
    v_gate = cfg.phases.gate_velocity_mm_s * 1e-3
    rest_speed = cfg.phases.rest_speed_mm_s * 1e-3
    x_start = slot_bounds(cfg)[1] + cfg.geometry.gate_thickness_mm * 1e-3
    session_start = time.perf_counter()
    last_checkpoint = session_start
    rate = _Rate(sim.step_count)

    def gate_offset() -> float:
        return sim.walls[gates[1]].x_front - x_start

    def checkpoint() -> Path:
        return write_checkpoint(checkpoint_path, {
            "engine": sim.get_state(), "left_gate": gates[0], "right_gate": gates[1],
            "wall_time_s": wall_before + (time.perf_counter() - session_start),
            "metadata": json.dumps(metadata), "powderbed_version": __version__})

    def status() -> dict:
        steps_per_s = rate.update(sim.step_count)
        remaining = schedule.end - sim.step_count
        return {"phase": schedule.phase(sim.step_count), "step": sim.step_count, "end_step": schedule.end,
                "time_s": sim.step_count * sim.dt, "end_time_s": schedule.end * sim.dt,
                "blade_x_m": gate_offset(), "wall_label": "gate offset",
                "n_particles": sim.n_particles, "removed": sim.removed_count,
                "kinetic_energy_J": sim.kinetic_energy(), "steps_per_s": steps_per_s,
                "eta_s": remaining / steps_per_s if steps_per_s > 0 else math.nan}

    def log_row() -> float:
        """Append a row of log.csv; return the rest_quantile speed (m/s)."""
        translational, speeds = _speeds(sim)
        quantile = float(np.quantile(speeds, cfg.phases.rest_quantile))
        log.append({"step": sim.step_count, "time_s": repr(sim.step_count * sim.dt),
                    "phase": schedule.phase(sim.step_count), "gate_offset_mm": repr(gate_offset() * 1e3),
                    "n_particles": sim.n_particles, "removed": sim.removed_count,
                    "kinetic_energy_J": repr(sim.kinetic_energy()),
                    "translational_kinetic_energy_J": repr(translational),
                    "speed_quantile_mm_s": repr(quantile * 1e3),
                    "wall_s": f"{wall_before + time.perf_counter() - session_start:.3f}",
                    "steps_per_s": f"{rate.update(sim.step_count):.1f}"})
        return quantile

    def set_gates(step: int) -> None:
        moving = schedule.settle_end <= step < schedule.release_end
        sim.set_wall_velocity(gates[0], -v_gate if moving else 0.0)
        sim.set_wall_velocity(gates[1], v_gate if moving else 0.0)

    at_rest = False
    with _InterruptFlag() as interrupt:
        def on_progress(_sim) -> bool:
            if progress is not None:
                progress(status())
            return interrupt.raised or time.perf_counter() - last_checkpoint >= cfg.output.checkpoint_interval_wall_s

        if sim.step_count == 0:
            log_row()
            set_gates(0)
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
            if step in (schedule.settle_end, schedule.release_end):
                set_gates(step)
            if step % schedule.log_every == 0 or step == schedule.end:
                quantile = log_row()
                if step >= schedule.release_end and quantile < rest_speed:
                    at_rest = True
                    break
            if progress is not None:
                progress(status())

    wall = wall_before + time.perf_counter() - session_start
    return _finish(cfg, sim, run, metadata, wall, at_rest)


def _finish(cfg: ReposeConfig, sim, run: RunDir, metadata: dict, wall: float, at_rest: bool) -> dict:
    from powderbed.analysis.repose import fit_flanks, plot_profile, surface_profile
    from powderbed.io import write_frame

    positions, radii = sim.positions, sim.radii
    x, h = surface_profile(positions, radii, cfg.fit.bin_um * 1e-6, (0.0, cfg.geometry.length_mm * 1e-3))
    d50_um = metadata["psd_sample"]["d50_um"]
    fit = fit_flanks(x, h, cfg.fit.flank_range, cfg.fit.min_points, cfg.fit.min_height_d50 * d50_um * 1e-6)
    frame = sim.to_frame()
    frame.metadata = {**metadata, **frame.metadata, "step": sim.step_count, "dt_s": sim.dt,
                      "removed_count": sim.removed_count, "angle_of_repose_deg": fit.angle_deg}
    run.record(FINAL, *([FINAL_VTK] if cfg.output.vtk else []), PROFILE_CSV, PROFILE_PNG)
    write_frame(frame, run.path / FINAL)
    if cfg.output.vtk:
        from powderbed.io.vtk import write as write_vtu
        write_vtu(frame, run.path / FINAL_VTK)
    _write_profile(run.path / PROFILE_CSV, x, h, fit)
    p = cfg.parameters()
    plot_profile(run.path / PROFILE_PNG, x, h, fit, positions, radii,
                 title=f"mu = {p['friction']:g}, mu_r = {p['rolling_friction']:g}, gamma = "
                       f"{p['surface_energy_mJ_m2']:g} mJ/m^2: {describe_angle(fit.to_dict())}"
                       + (f" (left {fit.left.angle_deg:.1f}, right {fit.right.angle_deg:.1f})"
                          if fit.status == "fitted" else ""))
    translational, speeds = _speeds(sim)
    summary = {
        **fit.to_dict(),
        "heap_height_over_d50": fit.heap_height_m * 1e6 / d50_um,
        "at_rest": at_rest,
        "end_time_s": sim.step_count * sim.dt,
        "speed_quantile_mm_s": float(np.quantile(speeds, cfg.phases.rest_quantile)) * 1e3,
        "translational_kinetic_energy_J": translational,
        "parameters": cfg.parameters(),
        "n_particles_initial": metadata["psd_sample"]["count"],
        "n_particles": sim.n_particles,
        "removed_count": sim.removed_count,
        "steps": sim.step_count,
        "dt_s": sim.dt,
        "wall_time_s": wall,
        "threads": sim.threads,
        **{k: metadata[k] for k in ("seed", "powderbed_version", "psd_sample", "scenario")},
        "files": {"config": CONFIG, "final": FINAL, "log": LOG, "profile": PROFILE_CSV, "figure": PROFILE_PNG,
                  **({"final_vtk": FINAL_VTK} if cfg.output.vtk else {})},
    }
    return run.write_summary(summary)


def describe_angle(summary: dict) -> str:
    """'angle 21.3 ± 1.0 deg', or the lower bound of a heap too steep to fit."""
    if math.isfinite(summary["angle_deg"]):
        return f"angle {summary['angle_deg']:.1f} ± {summary['angle_uncertainty_deg']:.1f} deg"
    if summary["status"] == "too steep":
        return f"flank too steep to fit: angle > {summary['steeper_than_deg']:.0f} deg"
    return (f"no heap ({summary['heap_height_mm']:.3f} mm high, below {summary['min_height_mm']:.3f} mm: "
            f"the powder spread into a layer)")


def _write_profile(path: Path, x: np.ndarray, h: np.ndarray, fit) -> None:
    from powderbed.analysis.repose import flank_indices

    left, right = flank_indices(h, fit.flank_range)
    flank = np.full(len(x), "", dtype=object)
    flank[left] = "left"
    flank[right] = "right"
    lines = ["x_mm,h_mm,flank"] + [f"{xi * 1e3:.6g},{hi * 1e3:.6g},{f}" for xi, hi, f in zip(x, h, flank)]
    write_bytes(path, lambda fh: fh.write(("\n".join(lines) + "\n").encode()))
