"""One or two spheres in LAMMPS with powderbed's contact model: the measurements of the model mapping.

Each function writes a tiny deck (the same `pair_style`, `pair_coeff`, wall fixes and van der
Waals commands as the spreading deck, from powderbed.lammps.model), runs it on one rank and
returns what LAMMPS reports. Used by tests/lammps and bench/lammps_fidelity.py.

    head_on(material, classes, r1, r2, speed, dt)  -> (time (s), gap (m), relative velocity (m/s)) rows
    force(material, classes, r1, r2, gap)          -> force on sphere 1 towards sphere 2 (N)

r2 None means sphere 1 against the substrate plane z = 0 (with `blade`, against the blade).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from powderbed.lammps.datafile import write_sphere_data
from powderbed.lammps.model import (RadiusClasses, package_note, pair_coeff_commands, pair_style_command,
                                    required_packages, wall_fix_commands, wall_group_commands, wall_vdw_commands)
from powderbed.lammps.runtime import require_packages, run_lammps
from powderbed.materials import Material

#: box of the probes (m): spheres up to 80 um apart along x, periodic y
BOX_LO = (0.0, 0.0, 0.0)
BOX_HI = (4e-4, 2e-4, 2e-4)
CENTRE = np.array([1e-4, 1e-4, 1e-4])
#: blade of the wall probe: front face at x = BLADE_FRONT, bottom edge at BLADE_BOTTOM, thickness BLADE_THICKNESS
BLADE_FRONT, BLADE_BOTTOM, BLADE_THICKNESS = 2e-4, 1.5e-4, 5e-5


def _deck(material: Material, classes: RadiusClasses, wall: str | None, dt: float, steps: int,
          every: int, observables: list[str], cohesive: bool, present: set[int], max_radius: float) -> str:
    lines = [package_note(material), "units si", "atom_style sphere", "atom_modify map array",
             "boundary f p f", "comm_modify vel yes", "read_data probe.data",
             "neighbor 2e-6 bin", "neigh_modify delay 0 every 1 check yes",
             pair_style_command(material, classes), *wall_group_commands(classes),
             *pair_coeff_commands(material, classes, cohesive, present), "fix integrate all nve/sphere"]
    if wall == "floor":
        lines += wall_fix_commands(material, classes, "floor", "wall/gran", "zplane 0.0 NULL", cohesive)
        lines += wall_vdw_commands(material, floor=cohesive, blade=None, max_radius=max_radius)
    elif wall == "blade":
        lines += [f"variable front equal {BLADE_FRONT!r}",
                  f"region blade block {BLADE_FRONT - BLADE_THICKNESS!r} {BLADE_FRONT!r} INF INF {BLADE_BOTTOM!r} INF"
                  " side out units box"]
        lines += wall_fix_commands(material, classes, "blade", "wall/gran/region", "region blade", cohesive)
        if cohesive:
            lines += wall_vdw_commands(material, floor=False, blade=("front", BLADE_THICKNESS, BLADE_BOTTOM),
                                       max_radius=max_radius)
    lines += [f"timestep {dt!r}"]
    lines += [f"variable obs{k} equal {expr}" for k, expr in enumerate(observables)]
    lines += ["thermo_style custom step " + " ".join(f"v_obs{k}" for k in range(len(observables))),
              "thermo_modify format float %.15g norm no", f"thermo {every}", f"run {steps}"]
    return "\n".join(lines) + "\n"


def run_probe(material: Material, classes: RadiusClasses, radii, positions, velocities, observables: list[str],
              dt: float, steps: int, every: int = 1, wall: str | None = None, cohesive: bool | None = None,
              density: float | None = None) -> np.ndarray:
    """Run spheres (radii (N,), positions, velocities (N, 3), SI) for `steps`; rows (step, observables...).

    `observables` are LAMMPS equal-style expressions (e.g. "fx[2]"), printed every `every` steps.
    """
    cohesive = material.surface_energy > 0 if cohesive is None else cohesive
    require_packages(required_packages(material))
    radii = np.asarray(radii, dtype=np.float64)
    with tempfile.TemporaryDirectory(prefix="powderbed-lammps-probe-") as tmp:
        work = Path(tmp)
        write_sphere_data(work / "probe.data", np.asarray(positions, dtype=np.float64), radii,
                          material.density if density is None else density, BOX_LO, BOX_HI,
                          velocities=np.asarray(velocities, dtype=np.float64), types=classes.type_of(radii),
                          n_types=classes.n)
        present = {int(kind) for kind in classes.type_of(radii)}
        (work / "in.probe").write_text(_deck(material, classes, wall, dt, steps, every, observables, cohesive,
                                             present, float(radii.max())))
        lines: list[str] = []
        run_lammps("in.probe", cwd=work, on_line=lines.append)
    rows, in_thermo = [], False
    for line in lines:
        fields = line.split()
        if fields[:1] == ["Step"]:
            in_thermo = True
        elif line.startswith("Loop time"):
            in_thermo = False
        elif in_thermo and len(fields) == len(observables) + 1:
            rows.append([float(value) for value in fields])
    return np.array(rows, dtype=np.float64)


def head_on(material: Material, classes: RadiusClasses, r1: float, r2: float | None, speed: float, dt: float,
            duration: float, gap: float, every: int = 1) -> np.ndarray:
    """Head-on approach at relative `speed` (m/s) from `gap` (m); rows (time, gap, relative normal velocity).

    A pair moves along x (the velocity of 2 relative to 1, positive when separating); with r2 None
    sphere 1 falls onto the floor (velocity vz, positive upwards).
    """
    steps = max(1, math.ceil(duration / dt))
    if r2 is None:
        positions, radii = [CENTRE[0], CENTRE[1], r1 + gap], [r1]
        rows = run_probe(material, classes, radii, [positions], [[0.0, 0.0, -speed]], [f"z[1]-{r1!r}", "vz[1]"],
                         dt, steps, every, wall="floor")
    else:
        m1, m2 = material.particle_mass(r1), material.particle_mass(r2)
        positions = [CENTRE, CENTRE + [r1 + r2 + gap, 0.0, 0.0]]
        velocities = [[speed * m2 / (m1 + m2), 0, 0], [-speed * m1 / (m1 + m2), 0, 0]]
        rows = run_probe(material, classes, [r1, r2], positions, velocities,
                         [f"x[2]-x[1]-{r1 + r2!r}", "vx[2]-vx[1]"], dt, steps, every)
    return np.column_stack([rows[:, 0] * dt, rows[:, 1], rows[:, 2]])


def force(material: Material, classes: RadiusClasses, r1: float, r2: float | None, gap: float,
          wall: str = "floor") -> float:
    """Attraction (> 0) or repulsion (< 0) of sphere 1 towards sphere 2 (or the wall) at rest at `gap` (m) (N).

    Measured with `run 0`: the force of the first evaluation, so a JKR neck forms only when the
    spheres overlap (gap <= 0).
    """
    if r2 is not None:
        positions = [CENTRE, CENTRE + [r1 + r2 + gap, 0.0, 0.0]]
        rows = run_probe(material, classes, [r1, r2], positions, np.zeros((2, 3)), ["fx[1]"], 1e-12, 0)
        return float(rows[-1, 1])
    if wall == "floor":
        rows = run_probe(material, classes, [r1], [[CENTRE[0], CENTRE[1], r1 + gap]], np.zeros((1, 3)),
                         ["fz[1]"], 1e-12, 0, wall="floor")
        return -float(rows[-1, 1])
    rows = run_probe(material, classes, [r1], [[BLADE_FRONT + r1 + gap, CENTRE[1], BLADE_BOTTOM + 2 * r1]],
                     np.zeros((1, 3)), ["fx[1]"], 1e-12, 0, wall="blade")
    return -float(rows[-1, 1])
