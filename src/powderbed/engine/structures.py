"""The named structures passed across the kernel boundary (jax-md style state).

Numba compiles a ``NamedTuple`` of arrays into a struct of pointers, so the outer drivers
(``integrator.advance``, ``integrator.compute_forces``) take five named structures instead of
45 positional arrays, and unpack them into the inner kernels (``pair_forces``, ``finish_step``,
``kick_drift``), which keep their flat argument lists so that the vectorised pair loop compiles
as before. The structures are views: building one copies no array.

Units: SI throughout (m, m/s, rad/s, kg, kg m^2, N, N m, s).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Bodies(NamedTuple):
    """Per-particle arrays the kernels read and write, all (N, ...) in the engine's order."""

    positions: np.ndarray  #: (N, 3) m; written back at the end of ``advance``
    velocities: np.ndarray  #: (N, 3) m/s
    omegas: np.ndarray  #: (N, 3) rad/s
    kinematics: np.ndarray  #: (N, 10) packed x, y, z, R, v, omega: what the pair loop streams
    masses: np.ndarray  #: (N,) kg
    inertia: np.ndarray  #: (N,) kg m^2
    inv_mass: np.ndarray  #: (N,) 1/kg
    inv_inertia: np.ndarray  #: (N,) 1/(kg m^2)
    force: np.ndarray  #: (N, 3) N
    torque: np.ndarray  #: (N, 3) N m
    reference: np.ndarray  #: (N, 3) m, positions at the last list build (skin check)
    wall_spring: np.ndarray  #: (N, walls, rows) m, tangential (and rolling, twisting) springs at walls
    wall_flags: np.ndarray  #: (N, walls) uint8 contact flags at walls
    wall_radius_jkr: np.ndarray  #: (N, walls) m, JKR contact radius at walls


class PairList(NamedTuple):
    """The half Verlet list in CSR form, its contact history and its split over threads."""

    row_start: np.ndarray  #: (N + 1,) int, row i holds the neighbours j > i of particle i
    neighbours: np.ndarray  #: (P,) int
    owner: np.ndarray  #: (P,) int, the row (particle i) of each pair
    spring: np.ndarray  #: (rows, P) m, tangential (and rolling, twisting) springs
    flags: np.ndarray  #: (P,) uint8 contact flags (touching, neck)
    radius_jkr: np.ndarray  #: (P,) m, JKR contact radius (Newton's starting point)
    bounds: np.ndarray  #: (threads + 1,) pair-index bounds of each thread's share
    spans: np.ndarray  #: (threads, 2) particle range each thread's forces touch
    buf: np.ndarray  #: (threads, N, 6) per-thread force and torque accumulators
    scratch: np.ndarray  #: (threads, fields, width) the vectorised pair loop's blocks: per-pair results
    gathered: np.ndarray  #: (threads, fields, width) the vectorised pair loop's blocks: per-pair kinematics
    part_bounds: np.ndarray  #: (threads + 1,) particle-index bounds of each thread's share
    reach: float  #: m, interaction range beyond contact (van der Waals, JKR pull-off)


#: the arrays of a PairList held in a checkpoint (the rest is derived from them)
PAIR_LIST_STATE_FIELDS = ("row_start", "neighbours", "spring", "flags", "radius_jkr")


class WallSet(NamedTuple):
    """The walls as arrays (see ``walls.wall_arrays``)."""

    kind: np.ndarray  #: (W,) int, KIND_PLANE or KIND_BLADE
    geometry: np.ndarray  #: (W, 3) m, plane height or blade front, bottom and thickness
    velocity: np.ndarray  #: (W,) m/s along x (blades)
    cohesive: np.ndarray  #: (W,) bool, JKR and van der Waals at this wall


class Domain(NamedTuple):
    """The box, gravity and the removal bounds."""

    periodic: np.ndarray  #: (3,) bool
    lo: np.ndarray  #: (3,) m
    lengths: np.ndarray  #: (3,) m
    gravity: np.ndarray  #: (3,) m/s^2
    removal_lo: np.ndarray  #: (3,) m, particles below are removed at the next rebuild
    removal_hi: np.ndarray  #: (3,) m


class StepControls(NamedTuple):
    """The step size and the guards of one ``advance`` call."""

    dt: float  #: s
    overlap_limit: float  #: largest overlap / smaller radius before the run stops
    half_skin: float  #: m, a displacement beyond it triggers a list rebuild
    energy_limit: float  #: J, kinetic energy beyond it stops the run
    #: m, how far the blades may move before the particles that may be near a wall are listed again
    #: (``forces.list_wall_candidates``; inf: every particle is tested every step)
    blade_travel: float = math.inf
