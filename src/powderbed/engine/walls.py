"""Walls (SPEC.md 2.5): the substrate plane and the moving blade.

Walls are described to the kernels by flat arrays: ``kind`` (int64), ``geometry``
(n_walls, 3) float64, ``velocity`` (n_walls,) along +x (m/s) and ``cohesion`` (bool).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

KIND_PLANE = 0
KIND_BLADE = 1


@dataclass(frozen=True)
class PlaneWall:
    """Horizontal plane z = ``z`` (m) acting on particles above it (normal +z).

    ``cohesion``: apply JKR and van der Waals against this wall when the material has
    gamma > 0.
    """

    z: float = 0.0
    cohesion: bool = True

    def __post_init__(self) -> None:
        if not math.isfinite(self.z):
            raise ValueError(f"PlaneWall.z = {self.z!r} must be a finite height in m")


@dataclass(frozen=True)
class BladeWall:
    """Rigid axis-aligned plate spanning the full width in y (SPEC 2.5).

    The plate occupies x_front - thickness <= x <= x_front, z >= z_bottom and moves at
    ``velocity`` (m/s) along +x. Spheres touch the closest point of that x-z
    cross-section: front face, bottom face or the edges. Lengths in m.
    """

    x_front: float = 0.0
    z_bottom: float = 100e-6
    thickness: float = 0.5e-3
    velocity: float = 0.0
    cohesion: bool = True

    def __post_init__(self) -> None:
        for name in ("x_front", "z_bottom", "thickness", "velocity"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"BladeWall.{name} = {getattr(self, name)!r} must be finite")
        if self.thickness <= 0:
            raise ValueError(f"BladeWall.thickness = {self.thickness!r} must be > 0 (m)")


def wall_arrays(walls: list[PlaneWall | BladeWall]):
    """(kind, geometry, velocity, cohesion) arrays of ``walls`` for the kernels."""
    n = len(walls)
    kind = np.zeros(n, dtype=np.int64)
    geometry = np.zeros((n, 3))
    velocity = np.zeros(n)
    cohesion = np.zeros(n, dtype=np.bool_)
    for k, w in enumerate(walls):
        cohesion[k] = w.cohesion
        if isinstance(w, PlaneWall):
            kind[k] = KIND_PLANE
            geometry[k, 0] = w.z
        else:
            kind[k] = KIND_BLADE
            geometry[k] = (w.x_front, w.z_bottom, w.thickness)
            velocity[k] = w.velocity
    return kind, geometry, velocity, cohesion


def walls_from_arrays(kind, geometry, velocity, cohesion) -> list[PlaneWall | BladeWall]:
    """Inverse of :func:`wall_arrays`."""
    walls: list[PlaneWall | BladeWall] = []
    for k in range(len(kind)):
        if kind[k] == KIND_PLANE:
            walls.append(PlaneWall(z=float(geometry[k, 0]), cohesion=bool(cohesion[k])))
        else:
            walls.append(BladeWall(x_front=float(geometry[k, 0]), z_bottom=float(geometry[k, 1]),
                                   thickness=float(geometry[k, 2]), velocity=float(velocity[k]),
                                   cohesion=bool(cohesion[k])))
    return walls


@njit(cache=True, inline="always")
def wall_contact(kind, geometry, x, y, z, radius):
    """Overlap and unit normal (wall -> particle) of a sphere against one wall.

    Returns (xi, nx, ny, nz); xi = R - distance to the closest wall point (m).
    """
    if kind == KIND_PLANE:
        return radius - (z - geometry[0]), 0.0, 0.0, 1.0
    # blade: closest point of the region [x_front - t, x_front] x [z_bottom, inf) in x-z
    x_front = geometry[0]
    z_bottom = geometry[1]
    x_back = x_front - geometry[2]
    cx = min(max(x, x_back), x_front)
    cz = max(z, z_bottom)
    dx = x - cx
    dz = z - cz
    d2 = dx * dx + dz * dz
    if d2 > 0.0:
        d = math.sqrt(d2)
        return radius - d, dx / d, 0.0, dz / d
    # centre inside the plate: push out through the nearest face
    to_front = x_front - x
    to_back = x - x_back
    to_bottom = z - z_bottom
    if to_front <= to_back and to_front <= to_bottom:
        return radius + to_front, 1.0, 0.0, 0.0
    if to_back <= to_bottom:
        return radius + to_back, -1.0, 0.0, 0.0
    return radius + to_bottom, 0.0, 0.0, -1.0


#: relative margin of ``may_touch``'s squared-distance test over ``wall_contact``'s rounded one
NEAR_MARGIN = 1e-9


@njit(cache=True, inline="always")
def may_touch(kind, geometry, x, z, radius, reach):
    """False only where ``wall_contact(...)[0] <= -reach`` for sure: a sphere of ``radius`` at
    (x, z) is farther than ``reach`` (m) from the wall. Without the square root of
    ``wall_contact`` (the blade's distance is compared squared, with a margin of NEAR_MARGIN for
    the rounding of both forms), so it may say True for a sphere a rounding error beyond reach;
    the caller then evaluates ``wall_contact`` itself."""
    if kind == KIND_PLANE:
        return radius - (z - geometry[0]) > -reach
    x_front = geometry[0]
    x_back = x_front - geometry[2]
    dx = x - min(max(x, x_back), x_front)
    dz = z - max(z, geometry[1])
    limit = radius + reach
    return dx * dx + dz * dz < limit * limit * (1.0 + NEAR_MARGIN)
