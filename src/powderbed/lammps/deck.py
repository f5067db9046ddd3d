"""The spreading scenario (SPEC.md 3) as a LAMMPS input deck.

The deck is plain LAMMPS input (units si) that runs with any LAMMPS build that has the
GRANULAR package, so it can be taken to a cluster as is:

- particles from a data file (`atom_style sphere`, per-atom diameter and density);
- atom types by radius class; `pair_style granular`: hertz/material (or jkr) + viscoelastic
  damping with eta_0 per pair of classes (powderbed.lammps.model) + mindlin tangential; with
  cohesion `hybrid/overlay` with `lepton/sphere` for the van der Waals attraction (package LEPTON,
  checked at the start of the deck);
- substrate: `fix wall/gran granular ... zplane 0 NULL`, one per wall group of classes;
- blade: a block region behind x_front, from z = H up, moving along +x through an
  equal-style variable of the simulated `time` (so a restart puts it back where it was),
  with `fix wall/gran/region` per wall group; van der Waals at the walls by `fix addforce`;
- periodic y; particles beyond x = L deleted by `fix evaporate`;
- the three phases as `run N upto` commands ending at absolute time steps, so a restart
  deck reruns the same commands from wherever the restart file stands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from powderbed.config import ScenarioConfig
from powderbed.lammps.model import (RadiusClasses, package_note, pair_coeff_commands, pair_style_command,
                                    radius_classes, wall_fix_commands, wall_fix_ids, wall_group_commands,
                                    wall_vdw_commands)
from powderbed.materials import Material
from powderbed.scenarios.rundir import CHECKPOINTS

#: file names inside the run directory
DATA_FILE = "lammps/initial.data"
DECK_FILE = "lammps/in.spreading"
RESUME_DECK_FILE = "lammps/in.resume"
RESTART_FILES = CHECKPOINTS["lammps"]  # the run directory's module owns the checkpoint names
FINAL_DUMP = "lammps/final.lammpstrj"
SNAPSHOT_DUMP = "lammps/snapshots/snap.*.lammpstrj"
#: per-atom columns of the final dump, in order
DUMP_COLUMNS = ("id", "radius", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")
#: steps between deletions of particles beyond x = L (at <= 0.1 m/s a particle moves < 3 um meanwhile)
REMOVAL_EVERY = 100
#: checkpoints are written every this many log intervals of simulated time
CHECKPOINT_LOG_INTERVALS = 5
#: columns of the thermo output, parsed into progress and log.csv
THERMO_COLUMNS = ("step", "time", "atoms", "ke", "c_erot", "v_blade_front")


@dataclass(frozen=True)
class Phase:
    """One phase of the run: its name and the absolute time step it ends at."""

    name: str
    end_step: int


@dataclass(frozen=True)
class SpreadingPlan:
    """Every SI number the deck needs, derived once from a ScenarioConfig.

    Attributes (SI): material, gravity (m/s^2), length L, width W, gap H, blade thickness,
    blade start (front face x), domain height (box top), dt (s), blade velocity (m/s),
    deposition end time (s), phases, log/checkpoint/snapshot intervals (steps),
    median radius R_50 (m, sets the neighbour skin), the radius classes (atom types) of the
    viscoelastic damping, cohesion switches.
    """

    material: Material
    gravity: float
    length: float
    width: float
    gap: float
    blade_thickness: float
    blade_start: float
    domain_height: float
    dt: float
    blade_velocity: float
    deposition_end: float
    phases: tuple[Phase, ...]
    log_every: int
    checkpoint_every: int
    snapshot_every: int
    median_radius: float
    classes: RadiusClasses
    substrate_cohesion: bool
    blade_cohesion: bool
    cohesionless_deposition: bool
    seed: int
    min_radius: float
    max_diameter: float

    @property
    def cohesive(self) -> bool:
        return self.material.surface_energy > 0

    @property
    def end_step(self) -> int:
        return self.phases[-1].end_step

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the LAMMPS box (m): behind the blade to L plus a removal margin, floor to top."""
        margin = max(self.max_diameter, 1e-6)
        lo = np.array([self.blade_start - self.blade_thickness - margin, 0.0, -margin])
        hi = np.array([self.length + 2.0 * margin, self.width, self.domain_height])
        return lo, hi

    def blade_front(self, time: float) -> float:
        """x of the blade's front face at simulated time `time` (m)."""
        return self.blade_start + self.blade_velocity * max(0.0, time - self.deposition_end)

    def phase_at(self, step: int) -> str:
        """Name of the phase that time step `step` belongs to."""
        for phase in self.phases:
            if step < phase.end_step:
                return phase.name
        return self.phases[-1].name


def plan_from_config(cfg: ScenarioConfig, radii: np.ndarray, dt: float) -> SpreadingPlan:
    """Derive the SI plan of a LAMMPS spreading run from a scenario config, its particles' radii (m), dt (s).

    Event steps are rounded as in the native engine's schedule, so both engines take the same steps.
    """
    g, ph = cfg.geometry, cfg.phases
    deposition_end = ph.deposition_s
    steps = [round(deposition_end / dt), round(cfg.spreading_end_s() / dt), round(ph.end_time_s / dt)]
    phases = tuple(Phase(name, end) for name, end in zip(("deposition", "spreading", "relaxation"), steps))
    log_every = max(1, round(cfg.output.log_interval_s / dt))
    snapshot_every = max(1, round(cfg.output.snapshot_interval_s / dt)) if cfg.output.snapshot_interval_s > 0 else 0
    if radii.size == 0:
        raise ValueError("a LAMMPS run needs particles (radii is empty)")
    material = cfg.material.to_material()
    return SpreadingPlan(
        material=material, gravity=cfg.material.gravity_m_s2,
        length=g.length_mm * 1e-3, width=g.width_mm * 1e-3, gap=g.gap_um * 1e-6,
        blade_thickness=g.blade_thickness_mm * 1e-3, blade_start=g.blade_start_x_mm * 1e-3,
        domain_height=cfg.domain_height_m(), dt=dt, blade_velocity=ph.blade_velocity_mm_s * 1e-3,
        deposition_end=deposition_end, phases=phases, log_every=log_every,
        checkpoint_every=log_every * CHECKPOINT_LOG_INTERVALS, snapshot_every=snapshot_every,
        median_radius=float(np.median(radii)), classes=radius_classes(material, float(np.min(radii)),
                                                                      float(np.max(radii))),
        substrate_cohesion=g.substrate_cohesion,
        blade_cohesion=g.blade_cohesion, cohesionless_deposition=cfg.preparation.cohesionless_deposition,
        seed=cfg.seed, min_radius=float(np.min(radii)), max_diameter=float(2.0 * np.max(radii)),
    )


def _contact_commands(plan: SpreadingPlan, cohesion: bool) -> list[str]:
    """pair_coeff of every class pair, the wall fixes of every wall group and the walls' van der Waals.

    `cohesion` False forces the non-cohesive model everywhere (the van der Waals overlay is scaled to 0).
    """
    m, classes = plan.material, plan.classes
    cohesive = cohesion and plan.cohesive
    floor_cohesive, blade_cohesive = cohesive and plan.substrate_cohesion, cohesive and plan.blade_cohesion
    lines = pair_coeff_commands(m, classes, cohesive)
    lines += wall_fix_commands(m, classes, "substrate", "wall/gran", "zplane 0.0 NULL", floor_cohesive)
    lines += wall_fix_commands(m, classes, "blade_wall", "wall/gran/region", "region blade", blade_cohesive)
    lines += wall_vdw_commands(m, floor_cohesive, ("blade_front", plan.blade_thickness, plan.gap)
                               if blade_cohesive else None, max_radius=0.5 * plan.max_diameter)
    return lines


def _uncontact_commands(plan: SpreadingPlan, cohesion: bool) -> list[str]:
    """`unfix` of what `_contact_commands(plan, cohesion)` defined, before it is redefined."""
    cohesive = cohesion and plan.cohesive
    ids = wall_fix_ids(plan.classes, "substrate") + wall_fix_ids(plan.classes, "blade_wall")
    walls = [wall for wall, on in (("floor", plan.substrate_cohesion), ("blade", plan.blade_cohesion))
             if cohesive and on]
    ids += [f"vdw_{wall}" for wall in walls]
    # the van der Waals fixes' dynamic groups and their zones (wall_vdw_commands), defined again with the model
    return ([f"unfix {fix}" for fix in ids] + [f"group vdw_{wall}_near delete" for wall in walls]
            + [f"region vdw_{wall}_zone delete" for wall in walls])


def build_deck(plan: SpreadingPlan, restart_file: str | None = None, restart_step: int = 0,
               provenance: str = "", start_step: int = 0) -> str:
    """The input deck; with `restart_file`, a deck continuing from it (at time step `restart_step`).

    `start_step` > 0 (without `restart_file`): the data file holds the state at that time step
    (e.g. a snapshot of another run), and the deck sets the step counter and the simulated time
    (`reset_timestep N time t`) so that the blade and the phases continue from there.

    All paths are relative to the run directory, where LAMMPS is started.
    """
    skin = 0.1 * 2.0 * plan.median_radius
    lines = [f"# powderbed spreading scenario (SPEC.md 3) for LAMMPS, units si. {provenance}".rstrip(),
             "# run from the run directory:  mpirun -n N lmp -in lammps/in.spreading -log lammps/log.lammps", ""]
    lines += [package_note(plan.material)]
    if restart_file is None:
        lines += [
            "units si", "atom_style sphere", "dimension 3",
            "boundary m p fm", "processors * * 1", "comm_modify vel yes",
            f"read_data {DATA_FILE}",
        ]
        if start_step:
            lines.append(f"reset_timestep {start_step} time {start_step * plan.dt:.17g}")
    else:
        lines += ["processors * * 1", f"read_restart {restart_file}", "comm_modify vel yes"]
    lines += [
        f"neighbor {skin:.10g} bin", "neigh_modify delay 0 every 1 check yes",
        f"timestep {plan.dt:.10g}",
        pair_style_command(plan.material, plan.classes),
        f"# {plan.classes.n} atom types = radius classes of the damping, {len(plan.classes.wall_groups)} wall groups",
        *wall_group_commands(plan.classes),
        "",
        "# blade: front face at x_front(t) = x0 + v_T max(0, t - t_deposition), bottom edge at z = H",
        f"variable blade_shift equal {plan.blade_velocity:.10g}*(time-{plan.deposition_end:.10g})"
        f"*(time>{plan.deposition_end:.10g})",
        f"variable blade_front equal {plan.blade_start:.10g}+v_blade_shift",
        f"region blade block {plan.blade_start - plan.blade_thickness:.10g} {plan.blade_start:.10g} INF INF "
        f"{plan.gap:.10g} INF move v_blade_shift NULL NULL side out units box",
        f"# particles beyond x = L are deleted every {REMOVAL_EVERY} steps",
        f"region beyond block {plan.length:.10g} INF INF INF INF INF units box",
        "",
        "fix integrate all nve/sphere",
        f"fix gravity all gravity {plan.gravity:.10g} vector 0 0 -1",
        f"fix removal all evaporate {REMOVAL_EVERY} 1000000000 beyond {plan.seed % 900000000 + 1}",
        "fix balance all balance 10000 1.1 shift xy 10 1.05",
        "compute erot all erotate/sphere",
        "thermo_style custom " + " ".join(THERMO_COLUMNS),
        "thermo_modify norm no lost error flush yes",
        f"thermo {plan.log_every}",
        f"restart {plan.checkpoint_every} {RESTART_FILES[0]} {RESTART_FILES[1]}",
    ]
    if plan.snapshot_every:
        lines += [f"dump snapshots all custom {plan.snapshot_every} {SNAPSHOT_DUMP} " + " ".join(DUMP_COLUMNS),
                  "dump_modify snapshots sort id time yes units yes"]
    installed: bool | None = None  # cohesion of the contact model currently defined in the deck
    for phase in plan.phases:
        if phase.end_step <= max(restart_step, start_step):
            continue
        cohesion = not (plan.cohesionless_deposition and phase.name == "deposition")
        lines += ["", f"# phase: {phase.name}, until t = {phase.end_step * plan.dt:.6g} s"]
        if installed is not None and cohesion != installed:
            lines += _uncontact_commands(plan, installed)
        if cohesion != installed:
            lines += _contact_commands(plan, cohesion)
            installed = cohesion
        lines.append(f"run {phase.end_step} upto")
    lines += ["", f"write_dump all custom {FINAL_DUMP} {' '.join(DUMP_COLUMNS)} modify sort id time yes units yes"]
    return "\n".join(lines) + "\n"
