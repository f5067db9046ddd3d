"""Particle arrays of the engine (SI units) and their add / remove / reorder operations."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numba import njit, prange

from powderbed.engine.structures import Bodies


#: columns of ParticleArrays.kinematics: x, y, z, R, v_x, v_y, v_z, w_x, w_y, w_z
KIN_COLUMNS = 10


@njit(cache=True, parallel=True)
def _take_rows(source, index):
    """source[index] for a C-contiguous (N, K) array and an int64 index: a parallel row copy (numpy's fancy
    indexing copies element by element on one core, 3 ms of a 10 ms list rebuild for 19 000 particles)."""
    out = np.empty((index.shape[0], source.shape[1]), dtype=source.dtype)
    for r in prange(index.shape[0]):
        k = index[r]
        for d in range(source.shape[1]):
            out[r, d] = source[k, d]
    return out


@njit(cache=True)
def all_inside(positions, lo, hi):
    """True when every position (N, 3) (m) lies within [lo, hi] (3,; m) on each axis; a NaN coordinate
    counts as inside, as numpy's comparisons have it. One pass, where the numpy test took 0.8 ms of a
    9 ms list rebuild for 19 000 particles."""
    for i in range(positions.shape[0]):
        for d in range(3):
            x = positions[i, d]
            if x < lo[d] or x > hi[d]:
                return False
    return True


def take_rows(array: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``array[index]`` (any shape, indexed along the first axis; ``index`` int or bool), as a new C-contiguous array."""
    index = np.flatnonzero(index) if index.dtype == np.bool_ else index.astype(np.int64, copy=False)
    flat = np.ascontiguousarray(array).reshape(array.shape[0], -1)
    return _take_rows(flat, index).reshape((index.shape[0],) + array.shape[1:])


def kinematics(positions, radii, velocities, omegas) -> np.ndarray:
    """Packed (N, KIN_COLUMNS) kinematics array."""
    return np.ascontiguousarray(np.column_stack([positions, radii, velocities, omegas]))


@dataclass
class ParticleArrays:
    """Per-particle arrays in the engine's internal (cell-sorted) order.

    Attributes:
        ids: (N,) int64 particle ids, unique, never reused.
        positions, velocities, omegas: (N, 3) m, m/s, rad/s.
        radii, masses, inertia: (N,) m, kg, kg m^2 (solid sphere, I = 2/5 m R^2).
        inv_mass, inv_inertia: (N,) 1/kg, 1/(kg m^2).
        force, torque: (N, 3) N, N m at the current state (velocity Verlet).
        reference: (N, 3) positions at the last neighbour-list rebuild (m).
        kinematics: (N, KIN_COLUMNS) what the force kernels read, packed per particle:
            position (m), radius (m), and the end-of-step velocity and angular velocity
            estimates used by the dissipative forces (m/s, rad/s).
        wall_spring, wall_flags, wall_radius_jkr: (N, n_walls, rows), (N, n_walls), (N, n_walls)
            contact history against each wall; rows = 3 (the tangential spring), or
            ``laws.RESISTANCE_SPRING_ROWS`` with rolling or twisting resistance.
    """

    ids: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    omegas: np.ndarray
    radii: np.ndarray
    masses: np.ndarray
    inertia: np.ndarray
    inv_mass: np.ndarray
    inv_inertia: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    reference: np.ndarray
    kinematics: np.ndarray
    wall_spring: np.ndarray
    wall_flags: np.ndarray
    wall_radius_jkr: np.ndarray

    @classmethod
    def empty(cls, n_walls: int = 0, spring_rows: int = 3) -> "ParticleArrays":
        z3 = np.zeros((0, 3))
        z1 = np.zeros(0)
        return cls(np.zeros(0, dtype=np.int64), z3, z3.copy(), z3.copy(), z1, z1.copy(), z1.copy(), z1.copy(),
                   z1.copy(), z3.copy(), z3.copy(), z3.copy(), np.zeros((0, KIN_COLUMNS)),
                   np.zeros((0, n_walls, spring_rows)),
                   np.zeros((0, n_walls), dtype=np.uint8), np.zeros((0, n_walls)))

    @classmethod
    def from_spheres(cls, ids, positions, velocities, omegas, radii, density: float,
                     n_walls: int, spring_rows: int = 3) -> "ParticleArrays":
        """Arrays for new spheres of material ``density`` (kg/m^3), at rest in their history."""
        n = len(ids)
        masses = 4.0 / 3.0 * np.pi * radii**3 * density
        inertia = 0.4 * masses * radii**2
        return cls(np.asarray(ids, dtype=np.int64), positions.copy(), velocities.copy(), omegas.copy(),
                   radii.copy(), masses, inertia, 1.0 / masses, 1.0 / inertia, np.zeros((n, 3)),
                   np.zeros((n, 3)), positions.copy(), kinematics(positions, radii, velocities, omegas),
                   np.zeros((n, n_walls, spring_rows)),
                   np.zeros((n, n_walls), dtype=np.uint8), np.zeros((n, n_walls)))

    def bodies(self) -> Bodies:
        """The kernels' view of these arrays (no copy)."""
        return Bodies(self.positions, self.velocities, self.omegas, self.kinematics, self.masses, self.inertia,
                      self.inv_mass, self.inv_inertia, self.force, self.torque, self.reference, self.wall_spring,
                      self.wall_flags, self.wall_radius_jkr)

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def take(self, index: np.ndarray) -> "ParticleArrays":
        """New arrays holding the particles ``index`` (reorder and/or subset)."""
        index = np.asarray(index)
        return ParticleArrays(**{f.name: take_rows(getattr(self, f.name), index) for f in fields(self)})

    def concatenate(self, other: "ParticleArrays") -> "ParticleArrays":
        return ParticleArrays(**{f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                                 for f in fields(self)})

    def add_wall_column(self) -> None:
        """Extend the wall-history arrays by one (empty) wall."""
        n = len(self)
        self.wall_spring = np.concatenate([self.wall_spring, np.zeros((n, 1, self.wall_spring.shape[2]))], axis=1)
        self.wall_flags = np.concatenate([self.wall_flags, np.zeros((n, 1), dtype=np.uint8)], axis=1)
        self.wall_radius_jkr = np.concatenate([self.wall_radius_jkr, np.zeros((n, 1))], axis=1)

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name).copy() for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict) -> "ParticleArrays":
        return cls(**{f.name: np.ascontiguousarray(data[f.name]) for f in fields(cls)})
