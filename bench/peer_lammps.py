"""LAMMPS as the performance peer: the settled-bed benchmark of bench/engine_throughput.py.

The same bed (same particles, dt, steps) runs in LAMMPS `pair_style granular`
(hertz/material or jkr, viscoelastic damping, Mindlin tangential) on a box periodic in
x and y with a granular floor at z = 0, on `ranks` MPI ranks of the mpich wheel.
Only the run loop is timed (LAMMPS's "Loop time", setup excluded).

    python bench/peer_lammps.py BED.npz [--steps 20000] [--ranks 1] [--cohesion]

BED.npz holds `positions` (N, 3) m, `radii` (N,) m, `box_lo`, `box_hi` (3,) m.
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
from pathlib import Path

import numpy as np

from powderbed.lammps.datafile import write_sphere_data
from powderbed.lammps.model import (DAMPING_TOLERANCE, RadiusClasses, pair_coeff_commands, pair_style_command,
                                    radius_classes, wall_fix_commands, wall_group_commands, wall_vdw_commands)
from powderbed.lammps.runtime import run_lammps
from powderbed.materials import GRAVITY, Material

#: gamma of the cohesive benchmark case when the material has none (J/m^2), issue 2
BENCH_SURFACE_ENERGY = 1e-4
#: Verlet skin of the LAMMPS neighbour list (m)
NEIGHBOUR_SKIN = 5e-6


def bed_deck(data_file: str, material: Material, classes: RadiusClasses, dt: float, steps: int,
             cohesive: bool) -> str:
    """The LAMMPS input deck of the settled-bed benchmark (units si), with the spreading deck's contact commands."""
    contact = "\n".join([pair_style_command(material, classes), *wall_group_commands(classes),
                         *pair_coeff_commands(material, classes, cohesive),
                         *wall_fix_commands(material, classes, "floor", "wall/gran", "zplane 0 NULL", cohesive),
                         *wall_vdw_commands(material, floor=cohesive, blade=None)])
    return f"""# powderbed settled-bed benchmark (peer run)
units si
atom_style sphere
boundary p p fm
comm_modify vel yes
read_data {data_file}
neighbor {NEIGHBOUR_SKIN:.10g} bin
neigh_modify delay 0 every 1 check yes
{contact}
fix integrate all nve/sphere
fix gravity all gravity {GRAVITY:.10g} vector 0 0 -1
timestep {dt:.10g}
compute contacts all contact/atom
compute contact_sum all reduce sum c_contacts
thermo_style custom step atoms ke c_contact_sum
thermo_modify norm no lost error
thermo {steps}
run {steps}
"""


def run_lammps_bed(positions: np.ndarray, radii: np.ndarray, box_lo, box_hi, material: Material, dt: float,
                   steps: int, cohesive: bool, ranks: int = 1, damping_tolerance: float = DAMPING_TOLERANCE) -> dict:
    """Run the settled bed in LAMMPS on `ranks` MPI ranks and time the run loop only.

    Args:
        positions: (N, 3) centres (m); radii: (N,) (m); box_lo, box_hi: (3,) box (m), periodic in x, y.
        material: contact parameters; for `cohesive` without a surface energy, gamma = 0.1 mJ/m^2.
        dt: time step (s); steps: number of steps; ranks: MPI ranks.
        damping_tolerance: of the radius classes (powderbed.lammps.model.radius_classes); inf gives one type.

    Returns:
        {"engine", "n", "steps", "wall_s", "particle_steps_per_s", "contacts_per_particle",
         "ranks", "threads" (cores used = ranks, one OpenMP thread each), "version", "cohesive",
         "types", "wall_groups"}.
        contacts_per_particle is the mean number of particle-particle contacts per particle
        (LAMMPS compute contact/atom) at the end of the run.
    """
    positions = np.asarray(positions, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    if cohesive and material.surface_energy <= 0:
        material = material.with_surface_energy(BENCH_SURFACE_ENERGY)
    lo = np.asarray(box_lo, dtype=np.float64).copy()
    hi = np.asarray(box_hi, dtype=np.float64).copy()
    lo[2] = min(lo[2], 0.0)
    hi[2] = max(hi[2], float(np.max(positions[:, 2] + radii)))
    with tempfile.TemporaryDirectory(prefix="powderbed-lammps-bed-") as tmp:
        work = Path(tmp)
        classes = radius_classes(material, float(radii.min()), float(radii.max()), tolerance=damping_tolerance)
        write_sphere_data(work / "bed.data", positions, radii, material.density, lo, hi,
                          types=classes.type_of(radii), n_types=classes.n)
        (work / "in.bed").write_text(bed_deck("bed.data", material, classes, dt, steps, cohesive))
        thermo_rows: list[list[str]] = []

        def keep_thermo(line: str) -> None:
            fields = line.split()
            if len(fields) == 4 and re.fullmatch(r"\d+", fields[0]):
                thermo_rows.append(fields)

        result = run_lammps("in.bed", ranks=ranks, cwd=work, on_line=keep_thermo)
    if not result.loop_times_s:
        raise RuntimeError(f"LAMMPS printed no loop time; see {result.log_file}")
    wall = result.loop_times_s[-1]
    n = len(radii)
    return {
        "engine": "lammps",
        "n": n,
        "steps": steps,
        "wall_s": wall,
        "particle_steps_per_s": n * steps / wall,
        "contacts_per_particle": float(thermo_rows[-1][3]) / n,
        "ranks": ranks,
        "threads": ranks,
        "cohesive": cohesive,
        "version": result.version,
        "types": classes.n,
        "wall_groups": len(classes.wall_groups),
    }


def load_bed(path: str | Path) -> dict:
    """Read a bed .npz with positions, radii, box_lo, box_hi (SI); name missing keys in the error."""
    path = Path(path)
    if not path.exists():
        raise SystemExit(f"bed file {path} not found: pass an .npz with positions, radii, box_lo, box_hi")
    with np.load(path) as data:
        missing = [key for key in ("positions", "radii", "box_lo", "box_hi") if key not in data]
        if missing:
            raise SystemExit(f"bed file {path} lacks {', '.join(missing)}: it needs positions, radii, box_lo, box_hi")
        return {key: np.array(data[key]) for key in ("positions", "radii", "box_lo", "box_hi")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bed", help=".npz with positions, radii, box_lo, box_hi (SI)")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--dt", type=float, default=2e-7, help="time step (s)")
    parser.add_argument("--ranks", type=int, default=1, help="MPI ranks")
    parser.add_argument("--cohesion", action=argparse.BooleanOptionalAction, default=False,
                        help="jkr with gamma = 0.1 mJ/m^2 instead of hertz/material")
    parser.add_argument("--damping-tolerance", type=float, default=DAMPING_TOLERANCE,
                        help="restitution tolerance of the radius classes (inf: one atom type)")
    args = parser.parse_args()
    bed = load_bed(args.bed)
    print(json.dumps(run_lammps_bed(bed["positions"], bed["radii"], bed["box_lo"], bed["box_hi"], Material(),
                                    args.dt, args.steps, args.cohesion, ranks=args.ranks,
                                    damping_tolerance=args.damping_tolerance)))


if __name__ == "__main__":
    main()
