"""Writing particles as a LAMMPS data file (`atom_style sphere`, SI units)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_sphere_data(path: str | Path, positions: np.ndarray, radii: np.ndarray, density: float,
                      box_lo, box_hi, ids: np.ndarray | None = None, velocities: np.ndarray | None = None,
                      title: str = "powderbed particles", types: np.ndarray | None = None,
                      n_types: int | None = None, angular_velocities: np.ndarray | None = None) -> Path:
    """Write spheres to a LAMMPS data file read by `read_data` with `atom_style sphere`.

    Args:
        positions: (N, 3) centres (m); radii: (N,) (m); density: rho_p (kg/m^3).
        box_lo, box_hi: (3,) box corners (m). ids: (N,) positive LAMMPS atom ids (default 1..N).
        velocities: (N, 3) (m/s) or None for particles at rest.
        angular_velocities: (N, 3) (rad/s) or None for no spin (written only with ``velocities``).
        types: (N,) atom types 1..n_types (default all 1); n_types: the number of types declared
        (default the largest type).
    """
    positions = np.asarray(positions, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    n = radii.shape[0]
    if positions.shape != (n, 3):
        raise ValueError(f"positions must have shape ({n}, 3), got {positions.shape}")
    ids = np.arange(1, n + 1, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
    if n and ids.min() < 1:
        raise ValueError("LAMMPS atom ids must be >= 1")
    types = np.ones(n, dtype=np.int64) if types is None else np.asarray(types, dtype=np.int64)
    n_types = int(types.max(initial=1)) if n_types is None else n_types
    if types.shape != (n,) or (n and (types.min() < 1 or types.max() > n_types)):
        raise ValueError(f"types must be {n} integers in 1..{n_types}")
    lo = np.asarray(box_lo, dtype=np.float64)
    hi = np.asarray(box_hi, dtype=np.float64)
    path = Path(path)
    with path.open("w") as out:
        out.write(f"{title}\n\n{n} atoms\n{n_types} atom types\n\n")
        for axis, name in enumerate("xyz"):
            out.write(f"{lo[axis]:.17g} {hi[axis]:.17g} {name}lo {name}hi\n")
        out.write("\nAtoms # sphere\n\n")
        table = np.column_stack([ids, types, 2.0 * radii, np.full(n, density), positions])
        np.savetxt(out, table, fmt=["%d", "%d", "%.17g", "%.17g", "%.17g", "%.17g", "%.17g"])
        if velocities is not None:
            velocities = np.asarray(velocities, dtype=np.float64).reshape(n, 3)
            out.write("\nVelocities\n\n")
            spins = (np.zeros((n, 3)) if angular_velocities is None
                     else np.asarray(angular_velocities, dtype=np.float64).reshape(n, 3))
            table = np.column_stack([ids, velocities, spins])
            np.savetxt(out, table, fmt=["%d"] + ["%.17g"] * 6)
    return path
