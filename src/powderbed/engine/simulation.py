"""``Simulation``: the public scripting API of the DEM engine (SPEC.md section 2).

Example (SI units)::

    sim = Simulation(Material(), box_lo=(0, 0, 0), box_hi=(1e-3, 1e-3, 1e-3))
    sim.add_particles(positions, radii)
    sim.add_wall(PlaneWall(z=0.0))
    sim.run(0.01, callback=lambda s: print(s.time, s.kinetic_energy()), callback_every=1000)
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import asdict, fields

import numba
import numpy as np

from powderbed.engine import history, neighbours
from powderbed.engine.forces import GATHER_FIELDS, SCRATCH_FIELDS, scratch_width
from powderbed.engine.integrator import (
    STATUS_DONE,
    STATUS_ENERGY,
    STATUS_NOT_FINITE,
    STATUS_OVERLAP,
    STATUS_REBUILD,
    SimulationUnstable,
    advance,
    compute_forces,
    kinetic_energy,
    list_near_wall_candidates,
)
from powderbed.engine.laws import (
    FLAG_NECK,
    adhesion_energy_bound,
    jkr_pull_off_overlap,
    largest_stable_time_step,
    law_parameters,
    spring_rows,
)
from powderbed.engine.state import ParticleArrays, all_inside
from powderbed.engine.structures import PAIR_LIST_STATE_FIELDS, Domain, PairList, StepControls, WallSet
from powderbed.engine.walls import BladeWall, PlaneWall, wall_arrays, walls_from_arrays
from powderbed.io.frame import Box, ParticleFrame
from powderbed.materials import GRAVITY, Material
from powderbed.threading_layer import check_layer

logger = logging.getLogger("powderbed.engine")

STATE_FORMAT = "powderbed.engine.state/1"
#: bonds per particle in the energy guard's adhesion budget (half of twelve neighbours, plus margin for walls)
BONDS_PER_PARTICLE = 7
#: arrays of the Verlet list held in a state (the rest is derived from them)
LIST_STATE_KEYS = PAIR_LIST_STATE_FIELDS

#: with threads=None, one thread per this many particles (at most all numba threads). Measured on 2
#: vCPUs (AMD Zen 3, TBB; bench/results/thread_rule/): a second thread pays from about 700 particles
#: dry (1.4-1.55x; 1.76x at 1500) and from 300 cohesive (1.2-1.35x; 1.5-2x at 1500); 500 keeps `quick` (932 particles,
#: run several layers at a time by a study) on one thread
PARTICLES_PER_THREAD = 500
#: default Verlet skin in mean diameters (2.3 um for the default PSD): a thinner skin means
#: fewer listed pairs (8 % faster on a settled bed than 0.1) but more frequent rebuilds
DEFAULT_SKIN_PER_DIAMETER = 0.06
#: the blades may move this many half skins before the particles that may be near a wall are listed
#: again (``forces.list_wall_candidates``; they are listed at every ``advance`` call, after each list
#: build, too); math.inf tests every particle at every step (the same results, bit for bit)
BLADE_TRAVEL_PER_HALF_SKIN = 1.0
#: cell length of the neighbour search as a fraction of the largest pair's reach (2 R_max +
#: interaction range + skin); each particle scans the cells within its own reach. Smaller cells
#: scan fewer candidates but cost more per cell: on the 4739-particle reference slice the build
#: took 1.9 / 2.6 / 3.5 ms at 1 / 0.5 / 0.34 (docs/engine.md)
CELL_FRACTION = 1.0
#: default overlap guard: stop when an overlap exceeds this fraction of the smaller radius
#: (beyond the pair's adhesive equilibrium). 0.05 stopped the quick preset at gamma = 0.5 as the
#: blade pushed the cohesive heap: with the SPEC's soft E = 2.3 MPa, a load of 1 uN on a 12 um
#: particle is a quasi-static overlap of 0.06 R, no instability (docs/engine.md, stability guard)
DEFAULT_MAX_OVERLAP_FRACTION = 0.25


def _as_array(value, shape, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric with shape {shape}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    return arr


class Simulation:
    """A DEM simulation of spheres of one material (SPEC.md 2).

    Args:
        material: particle (and wall) material.
        box_lo, box_hi: (3,) box corners (m). Periodic axes wrap at these bounds; open
            axes do not confine particles (use walls and ``set_removal``).
        periodic: periodicity along x, y, z (z cannot be periodic).
        dt: time step (s); None -> 0.2 x the Rayleigh time of the smallest particle, fixed
            at the first run.
        gravity: (3,) acceleration (m/s^2).
        threads: number of threads (None: all numba threads, but at most one per
            PARTICLES_PER_THREAD particles).
        skin: Verlet skin (m); None -> DEFAULT_SKIN_PER_DIAMETER x the mean particle diameter at
            the first build.
        max_overlap_fraction: the run stops when an overlap exceeds this fraction of the
            smaller radius.
        energy_growth_limit: the run stops when the kinetic energy exceeds this multiple of
            the energy available at the start of ``run`` (kinetic + gravitational + moving
            walls).
    """

    def __init__(self, material: Material | None = None, box_lo=(0.0, 0.0, 0.0), box_hi=(1.0, 1.0, 1.0),
                 periodic=(False, True, False), dt: float | None = None, gravity=(0.0, 0.0, -GRAVITY),
                 threads: int | None = None, skin: float | None = None,
                 max_overlap_fraction: float = DEFAULT_MAX_OVERLAP_FRACTION,
                 energy_growth_limit: float = 100.0):
        self._material = material if material is not None else Material()
        if not isinstance(self._material, Material):
            raise ValueError("material must be a powderbed.Material")
        self._box = Box(_as_array(box_lo, (3,), "box_lo"), _as_array(box_hi, (3,), "box_hi"),
                        np.asarray(periodic, dtype=bool).reshape(3))
        if self._box.periodic[2]:
            raise ValueError("periodic=(.., .., True): the z axis cannot be periodic (gravity acts along it)")
        self._gravity = _as_array(gravity, (3,), "gravity")
        self._dt: float | None = None
        self._list: PairList | None = None
        if dt is not None:
            self.dt = dt
        self._chunks_per_thread = 1
        self.threads = threads
        if skin is not None and not (math.isfinite(skin) and skin > 0):
            raise ValueError(f"skin = {skin!r} must be a positive length in m")
        self._skin = skin
        if not (0 < max_overlap_fraction < 1):
            raise ValueError(f"max_overlap_fraction = {max_overlap_fraction!r} must lie in (0, 1)")
        self.max_overlap_fraction = float(max_overlap_fraction)
        if not energy_growth_limit > 1:
            raise ValueError(f"energy_growth_limit = {energy_growth_limit!r} must exceed 1")
        self.energy_growth_limit = float(energy_growth_limit)
        self._p = ParticleArrays.empty(0, spring_rows(self._material))
        self._walls: list[PlaneWall | BladeWall] = []
        self._wall_kind, self._wall_geometry, self._wall_velocity, self._wall_cohesion = wall_arrays([])
        self._removal_lo = np.full(3, -np.inf)
        self._removal_hi = np.full(3, np.inf)
        self._next_id = 0
        self._time_origin = 0.0  # time (s) at step _step_origin; time = origin + steps since x dt
        self._step_origin = 0
        self.step_count = 0
        self.removed_count = 0
        #: particles removed through each bound: {"x_min", "x_max", ..., "z_max"} -> [count, solid volume (m^3)]
        self.removed_by_bound = {f"{a}_{side}": [0, 0.0] for a in "xyz" for side in ("min", "max")}
        self.rebuild_count = 0  # neighbour-list builds so far (diagnostic)
        self._blade_travel_per_half_skin = BLADE_TRAVEL_PER_HALF_SKIN
        self._pending_history = None
        self._forces_valid = False
        self._reported_dt = False

    # ---------------------------------------------------------------- settings
    @property
    def material(self) -> Material:
        return self._material

    @property
    def box(self) -> Box:
        return Box(self._box.lo.copy(), self._box.hi.copy(), self._box.periodic.copy())

    @property
    def threads(self) -> int:
        """Threads used by the kernels. With ``threads=None`` at most one thread per
        PARTICLES_PER_THREAD particles (parallel regions cost more than they save below)."""
        return self.threads_for(len(self._p))

    def threads_for(self, n_particles: int) -> int:
        """The threads the kernels would use for ``n_particles`` particles (the rule of
        :attr:`threads`): e.g. the most a run used, at its initial particle count."""
        if self._threads_request is None:
            limit = numba.config.NUMBA_NUM_THREADS
            return int(min(limit, max(1, int(n_particles) // PARTICLES_PER_THREAD)))
        return self._threads_request

    @threads.setter
    def threads(self, value: int | None) -> None:
        limit = numba.config.NUMBA_NUM_THREADS
        if value is not None and not (isinstance(value, (int, np.integer)) and 1 <= value <= limit):
            raise ValueError(f"threads = {value!r} must be an integer from 1 to {limit} (NUMBA_NUM_THREADS)")
        self._threads_request = None if value is None else int(value)
        if self._list is not None:
            self._split_work()

    @property
    def chunks_per_thread(self) -> int:
        """Work chunks per thread in each parallel kernel (default 1). More chunks let a
        work-stealing threading layer (``tbb``) move work off a stalled core; each chunk keeps
        its own force buffer, so a run stays deterministic for a given chunk count, but it
        differs at round-off from a run with another chunk count."""
        return self._chunks_per_thread

    @chunks_per_thread.setter
    def chunks_per_thread(self, value: int) -> None:
        if not (isinstance(value, (int, np.integer)) and 1 <= value <= 64):
            raise ValueError(f"chunks_per_thread = {value!r} must be an integer from 1 to 64")
        self._chunks_per_thread = int(value)
        if self._list is not None:
            self._split_work()

    @property
    def dt(self) -> float:
        """Time step (s)."""
        if self._dt is None:
            if len(self._p) == 0:
                raise ValueError("dt is not set and there are no particles to derive it from: "
                                 "add particles or pass dt=... (s)")
            self._dt = self._material.default_time_step(float(self._p.radii.min()))
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"dt = {value!r} must be a positive time step in s")
        if self._dt is not None:
            self.time = self.time  # rebase: the steps so far keep their old dt
        self._dt = float(value)

    @property
    def time(self) -> float:
        """Simulated time (s): a function of the step count (the same however the steps were
        split into calls, so that a resumed run keeps bit-identical times)."""
        steps = self.step_count - self._step_origin
        return self._time_origin + steps * self._dt if steps else self._time_origin

    @time.setter
    def time(self, value: float) -> None:
        self._time_origin = float(value)
        self._step_origin = self.step_count

    @property
    def _prm(self) -> tuple:
        """Contact-law parameters (a tuple) for the material and the time step (dashpot cap)."""
        return law_parameters(self._material, self._dt, self.max_overlap_fraction)

    @property
    def gravity(self) -> np.ndarray:
        return self._gravity.copy()

    def set_surface_energy(self, gamma: float) -> None:
        """Switch cohesion: set the surface energy gamma (J/m^2); 0 removes JKR necks and vdW."""
        self._material = self._material.with_surface_energy(float(gamma))
        self._invalidate_list()
        if gamma == 0:
            clear = np.uint8(~FLAG_NECK & 0xFF)
            self._p.wall_flags &= clear
            self._p.wall_radius_jkr[:] = 0.0
            if self._pending_history is not None:
                lo, hi, spring, flags, radius = self._pending_history
                self._pending_history = (lo, hi, spring, flags & clear, np.zeros_like(radius))
        self._forces_valid = False

    def set_removal(self, x_min: float | None = None, x_max: float | None = None,
                    y_min: float | None = None, y_max: float | None = None,
                    z_min: float | None = None, z_max: float | None = None) -> None:
        """Remove (and count) particles whose centre leaves these bounds (m); None = unbounded."""
        lo = [x_min, y_min, z_min]
        hi = [x_max, y_max, z_max]
        for d, axis in enumerate("xyz"):
            if self._box.periodic[d] and (lo[d] is not None or hi[d] is not None):
                raise ValueError(f"set_removal: the {axis} axis is periodic, particles cannot leave it")
        self._removal_lo = np.array([-np.inf if v is None else float(v) for v in lo])
        self._removal_hi = np.array([np.inf if v is None else float(v) for v in hi])
        if np.any(self._removal_lo >= self._removal_hi):
            raise ValueError(f"set_removal: lower bounds {self._removal_lo} must be below upper {self._removal_hi}")

    # ---------------------------------------------------------------- particles
    def add_particles(self, positions, radii, velocities=None, angular_velocities=None) -> np.ndarray:
        """Add spheres: positions (N, 3) m, radii (N,) m, optional velocities (m/s) and
        angular velocities (rad/s). Returns their new ids (int64)."""
        radii = np.atleast_1d(np.asarray(radii, dtype=np.float64))
        n = radii.shape[0]
        positions = _as_array(positions, (n, 3), "positions").copy()
        if not np.all(radii > 0):
            raise ValueError("radii must be positive (m)")
        vel = np.zeros((n, 3)) if velocities is None else _as_array(velocities, (n, 3), "velocities")
        omg = np.zeros((n, 3)) if angular_velocities is None else _as_array(
            angular_velocities, (n, 3), "angular_velocities")
        for d in range(3):
            if self._box.periodic[d]:
                lo, length = self._box.lo[d], self._box.lengths[d]
                positions[:, d] = lo + np.mod(positions[:, d] - lo, length)
                positions[positions[:, d] >= lo + length, d] = lo
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._invalidate_list()
        new = ParticleArrays.from_spheres(ids, positions, vel, omg, radii, self._material.density, len(self._walls),
                                          spring_rows(self._material))
        self._p = self._p.concatenate(new)
        self._next_id += n
        self._forces_valid = False
        return ids.copy()

    def remove_particles(self, ids) -> None:
        """Remove the particles with these ids (not counted in ``removed_count``)."""
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        missing = np.setdiff1d(ids, self._p.ids)
        if missing.size:
            raise ValueError(f"remove_particles: unknown particle ids {missing[:10].tolist()}")
        self._invalidate_list()
        self._p = self._p.take(~np.isin(self._p.ids, ids))
        self._forces_valid = False

    # ---------------------------------------------------------------- walls
    def add_wall(self, wall: PlaneWall | BladeWall) -> int:
        """Add a wall; returns its index for ``set_wall_velocity`` / ``walls``."""
        if not isinstance(wall, (PlaneWall, BladeWall)):
            raise ValueError("add_wall takes a PlaneWall or a BladeWall")
        self._walls = self.walls + [wall]
        self._wall_kind, self._wall_geometry, self._wall_velocity, self._wall_cohesion = wall_arrays(self._walls)
        self._p.add_wall_column()
        self._forces_valid = False
        return len(self._walls) - 1

    @property
    def walls(self) -> list[PlaneWall | BladeWall]:
        """Walls in their current positions and velocities."""
        return walls_from_arrays(self._wall_kind, self._wall_geometry, self._wall_velocity, self._wall_cohesion)

    def set_wall_velocity(self, wall: int, velocity: float) -> None:
        """Set a blade's velocity along +x (m/s)."""
        if not (0 <= wall < len(self._wall_kind)) or not isinstance(self.walls[wall], BladeWall):
            raise ValueError(f"set_wall_velocity: wall {wall!r} is not a BladeWall index of this simulation")
        if not math.isfinite(velocity):
            raise ValueError(f"set_wall_velocity: velocity {velocity!r} must be finite (m/s)")
        self._wall_velocity[wall] = float(velocity)

    # ---------------------------------------------------------------- read state
    def _order(self) -> np.ndarray:
        return np.argsort(self._p.ids, kind="stable")

    @property
    def n_particles(self) -> int:
        return len(self._p)

    @property
    def ids(self) -> np.ndarray:
        """(N,) particle ids, ascending; all per-particle properties use this order."""
        return self._p.ids[self._order()]

    @property
    def positions(self) -> np.ndarray:
        return self._p.positions[self._order()]

    @property
    def velocities(self) -> np.ndarray:
        return self._p.velocities[self._order()]

    @property
    def angular_velocities(self) -> np.ndarray:
        return self._p.omegas[self._order()]

    @property
    def radii(self) -> np.ndarray:
        return self._p.radii[self._order()]

    @property
    def masses(self) -> np.ndarray:
        return self._p.masses[self._order()]

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy (J)."""
        return float(kinetic_energy(self._p.velocities, self._p.omegas, self._p.masses, self._p.inertia))

    def contacts_per_particle(self) -> float:
        """Mean number of particle-particle contacts (xi > 0) per particle."""
        if len(self._p) == 0:
            return 0.0
        self._ensure_list()
        lst = self._list
        n = neighbours.count_contacts(self._p.positions, self._p.radii, lst.row_start, lst.neighbours,
                                      self._box.periodic, self._box.lengths)
        return 2.0 * n / len(self._p)

    def time_step_report(self, impact_speed: float = 0.1) -> dict[str, float]:
        """dt beside the Rayleigh time of the smallest particle and the Hertz contact time of
        the smallest pair at ``impact_speed`` (m/s), as ratios (SPEC 2.6)."""
        if len(self._p) == 0:
            raise ValueError("time_step_report needs particles")
        r_min = float(self._p.radii.min())
        t_r = self._material.rayleigh_time(r_min)
        t_c = self._material.hertz_contact_time(r_min, r_min, impact_speed)
        return {"dt_s": self.dt, "rayleigh_time_s": t_r, "hertz_contact_time_s": t_c,
                "dt_over_rayleigh": self.dt / t_r, "dt_over_hertz_contact": self.dt / t_c,
                "min_radius_m": r_min, "impact_speed_m_s": impact_speed}

    def to_frame(self, metadata: dict | None = None) -> ParticleFrame:
        """Current configuration as a ParticleFrame (ids ascending)."""
        meta = {"source": "powderbed.engine", "material": self._material.to_dict(), "dt_s": self._dt,
                "step_count": self.step_count, "removed_count": self.removed_count,
                "walls": [dict(type=type(w).__name__, **asdict(w)) for w in self.walls]}
        meta.update(metadata or {})
        order = self._order()
        return ParticleFrame(positions=self._p.positions[order], radii=self._p.radii[order], box=self.box,
                             ids=self._p.ids[order], velocities=self._p.velocities[order],
                             angular_velocities=self._p.omegas[order], time=self.time, metadata=meta)

    # ---------------------------------------------------------------- neighbour list
    @property
    def _cohesive(self) -> bool:
        return self._material.surface_energy > 0

    def _reach_extra(self) -> float:
        """Interaction range beyond contact (m): D_max and the JKR pull-off distance."""
        if not self._cohesive or len(self._p) == 0:
            return 0.0
        r_max = float(self._p.radii.max())
        pull_off = jkr_pull_off_overlap(r_max, self._material.surface_energy, self._material.effective_modulus)
        return max(self._material.vdw_max_distance, pull_off)

    def _invalidate_list(self) -> None:
        if self._list is not None:
            lst = self._list
            self._pending_history = history.export_active(lst.row_start, lst.neighbours, self._p.ids, lst.spring,
                                                          lst.flags, lst.radius_jkr)
            self._list = None

    def _ensure_list(self) -> None:
        if self._list is None:
            self._rebuild(sort=True)

    def _rebuild(self, sort: bool) -> None:
        """Remove escaped particles, sort by cell, rebuild the Verlet list, carry history over."""
        previous = None
        if self._list is not None:  # carried over directly below (no export / import by keys)
            lst = self._list
            previous = (lst.row_start, lst.neighbours, self._p.ids, lst.spring, lst.flags, lst.radius_jkr)
            self._list = None
        p = self._p
        if not all_inside(p.positions, self._removal_lo, self._removal_hi):
            below = p.positions < self._removal_lo
            above = p.positions > self._removal_hi
            inside = ~np.any(below | above, axis=1)
            self.removed_count += int((~inside).sum())
            volume = 4.0 / 3.0 * np.pi * p.radii**3
            # each particle is counted once, at the first bound it crossed in the order x, y, z
            first = np.argmax(below | above, axis=1)
            for k in np.flatnonzero(~inside):
                d = int(first[k])
                key = f"{'xyz'[d]}_{'min' if below[k, d] else 'max'}"
                self.removed_by_bound[key][0] += 1
                self.removed_by_bound[key][1] += float(volume[k])
            p = p.take(inside)
        if self._skin is None:
            self._skin = DEFAULT_SKIN_PER_DIAMETER * float(2.0 * p.radii.mean()) if len(p) else 1e-6
        reach = self._reach_extra()
        cell_min = self._cell_min(p.radii, reach)
        box_len = self._box.lengths
        for d in range(2):
            if self._box.periodic[d] and box_len[d] <= 2.0 * cell_min:
                raise ValueError(f"the periodic box length along {'xy'[d]} ({box_len[d]:.4g} m) must exceed twice "
                                 f"the largest interaction distance ({cell_min:.4g} m); enlarge the box")
        if sort:
            p.reference = p.positions.copy()
        origin, length, count = self._cell_grid(p.reference, cell_min)
        keys = neighbours.cell_keys(p.reference, origin, length, count)
        if sort or np.any(np.diff(keys) < 0):
            order = np.argsort(keys, kind="stable")
            p = p.take(order)
            keys = keys[order]
        self._p = p
        start = neighbours.cell_starts(keys, int(count.prod()))
        row_start, nbr = neighbours.build_half_list(p.reference, p.radii, start, origin, length, count,
                                                    self._box.periodic, box_len, reach + self._skin)
        if previous is not None:
            spring, flags, radius_jkr = history.carry_over(*previous, row_start, nbr, p.ids)
        elif self._pending_history is not None:
            spring, flags, radius_jkr = history.import_entries(row_start, nbr, p.ids, *self._pending_history)
        else:
            rows = spring_rows(self._material)
            spring, flags, radius_jkr = np.zeros((rows, nbr.size)), np.zeros(nbr.size, np.uint8), np.zeros(nbr.size)
        history.contacts_first(row_start, nbr, spring, flags, radius_jkr, p.positions, p.radii, self._box.periodic,
                               box_len)
        self._pending_history = None
        self.rebuild_count += 1
        self._install_list({"row_start": row_start, "neighbours": nbr, "spring": spring, "flags": flags,
                            "radius_jkr": radius_jkr}, reach)

    def _cell_min(self, radii: np.ndarray, reach: float) -> float:
        """Smallest cell of the list's grid (m): the largest pair's centre distance within ``reach`` (m)
        beyond contact, plus the skin."""
        return 2.0 * (float(radii.max()) if len(radii) else 0.0) + reach + self._skin

    def _cell_grid(self, positions: np.ndarray, cell_min: float):
        """``neighbours.cell_grid`` of the list for ``positions`` (m) with cells of at least ``cell_min`` (m)."""
        return neighbours.cell_grid(positions, self._box.lo, self._box.hi, self._box.periodic,
                                    CELL_FRACTION * cell_min)

    def _install_list(self, arrays: dict, reach: float) -> None:
        """Make ``arrays`` (LIST_STATE_KEYS) the Verlet list, with the derived work split."""
        row_start, nbr = arrays["row_start"], arrays["neighbours"]
        owner = np.repeat(np.arange(len(self._p), dtype=nbr.dtype), np.diff(row_start))
        self._list = PairList(row_start=row_start, neighbours=nbr, owner=owner, spring=arrays["spring"],
                              flags=arrays["flags"], radius_jkr=arrays["radius_jkr"], bounds=None, spans=None,
                              buf=None, scratch=None, gathered=None, part_bounds=None, reach=float(reach))
        self._split_work()

    def _split_work(self) -> None:
        """Share the pairs and the particles out over threads x chunks_per_thread chunks (with their buffers)."""
        lst = self._list
        n = len(self._p)
        chunks = self.threads * self._chunks_per_thread
        bounds, spans = neighbours.split_rows(lst.row_start, lst.neighbours, chunks)
        self._list = lst._replace(
            bounds=bounds, spans=spans, part_bounds=np.linspace(0, n, chunks + 1).astype(np.int64),
            buf=np.zeros((chunks, n, 6)),
            scratch=np.zeros((chunks, SCRATCH_FIELDS, scratch_width(lst.row_start))),
            gathered=np.zeros((chunks, GATHER_FIELDS, scratch_width(lst.row_start))))

    # ---------------------------------------------------------------- stepping
    def _wall_cohesive(self) -> np.ndarray:
        return self._wall_cohesion & self._cohesive

    def _wall_set(self) -> WallSet:
        return WallSet(self._wall_kind, self._wall_geometry, self._wall_velocity, self._wall_cohesive())

    def _domain(self) -> Domain:
        return Domain(self._box.periodic, self._box.lo, self._box.lengths, self._gravity, self._removal_lo,
                      self._removal_hi)

    def _controls(self, energy_limit: float) -> StepControls:
        """The step size and guards of an ``advance`` call, with ``energy_limit`` (J); the blades may move
        ``_blade_travel_per_half_skin`` half skins before the particles near a wall are listed again."""
        half_skin = 0.5 * self._skin
        return StepControls(float(self._dt), float(self.max_overlap_fraction), half_skin, float(energy_limit),
                            float(self._blade_travel_per_half_skin * half_skin))

    def _wall_candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """The particles that may be near a wall, per chunk, as ``advance`` lists them now (for the benches)."""
        candidates = np.empty(len(self._p), dtype=np.int64)
        counts = np.zeros(self._list.part_bounds.shape[0] - 1, dtype=np.int64)
        list_near_wall_candidates(self._p.bodies(), self._list, self._wall_set(), self._domain(), self._cohesive,
                                  self._controls(np.inf), candidates, counts)
        return candidates, counts

    def _evaluate_forces(self) -> float:
        """Forces at the current state without advancing the contact history."""
        return compute_forces(self._p.bodies(), self._p.radii, self._list, self._wall_set(), self._domain(),
                              self._prm, self._cohesive, self.max_overlap_fraction)

    def _available_energy(self) -> float:
        """Kinetic + gravitational (above the lowest particle or plane) + moving-wall energy +
        the adhesion energy the contacts could release (J): what the energy guard compares
        against, so that sticking collisions and snap-in never trip it."""
        p = self._p
        g = float(np.linalg.norm(self._gravity))
        energy = self.kinetic_energy()
        if self._cohesive and len(p):
            m = self._material
            # each particle bonds to at most about twelve others (and a wall): six bonds per particle,
            # each bounded with the wall's R* = R_i, the largest R* the particle can have
            energy += BONDS_PER_PARTICLE * float(np.sum(adhesion_energy_bound(
                p.radii, m.surface_energy, m.effective_modulus, m.vdw_min_distance)))
        if g > 0 and len(p):
            height = -(p.positions @ self._gravity) / g
            floor = height.min() - p.radii.max()
            for w in self.walls:
                if isinstance(w, PlaneWall):
                    floor = min(floor, -w.z * self._gravity[2] / g)
            energy += float(np.sum(p.masses * g * (height - floor)))
        if len(self._wall_velocity):
            energy += 0.5 * float(p.masses.sum()) * float(np.max(np.abs(self._wall_velocity))) ** 2
        return energy

    def step(self, n_steps: int = 1, callback: Callable | None = None, callback_every: int | None = None) -> None:
        """Advance ``n_steps`` time steps; ``callback(sim)`` every ``callback_every`` steps
        (default 1000) may return True to stop early."""
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 0):
            raise ValueError(f"n_steps = {n_steps!r} must be a non-negative integer")
        if callback_every is not None and not (isinstance(callback_every, (int, np.integer)) and callback_every > 0):
            raise ValueError(f"callback_every = {callback_every!r} must be a positive number of steps")
        every = int(callback_every) if callback_every is not None else 1000
        if len(self._p) == 0:
            raise ValueError("the simulation has no particles: call add_particles first")
        dt = self.dt
        numba.set_num_threads(self.threads)
        if not self._reported_dt:
            self._reported_dt = True
            rep = self.time_step_report()
            logger.info("dt = %.4g s = %.3f x Rayleigh time (%.4g s) = %.4f x Hertz contact time of the smallest "
                        "pair at %.2g m/s (%.4g s)", dt, rep["dt_over_rayleigh"], rep["rayleigh_time_s"],
                        rep["dt_over_hertz_contact"], rep["impact_speed_m_s"], rep["hertz_contact_time_s"])
        limit = largest_stable_time_step(self._material, float(self._p.radii.min()), self.max_overlap_fraction)
        if dt > limit:
            default = self._material.default_time_step(float(self._p.radii.min()))
            raise SimulationUnstable(
                f"the time step dt = {dt:.4g} s is too large to integrate the contacts of the smallest particle "
                f"(radius {float(self._p.radii.min()):.3g} m) stably: it allows at most {limit:.4g} s (its stiffest "
                f"contact mode, the tangential spring on a wall at the deepest overlap the guard allows). Use a "
                f"smaller time step, e.g. the default dt = {default:.4g} s (Simulation(..., dt=None) or "
                f"sim.dt = {default:.4g}).")
        self._ensure_list()
        if not self._forces_valid:
            worst = self._evaluate_forces()
            self._forces_valid = True
            if worst > self.max_overlap_fraction:
                raise ValueError(f"particles overlap by {worst:.3g} of the smaller radius before the run (limit "
                                 f"max_overlap_fraction = {self.max_overlap_fraction:g}): place them without overlap "
                                 f"(e.g. powderbed.scenarios.generation.place_without_overlap)")
        check_layer()
        energy = self._available_energy()
        energy_limit = self.energy_growth_limit * energy if energy > 0 else np.inf
        done = 0
        resume = False
        while done < n_steps:
            todo = min(n_steps - done, every - (self.step_count % every)) if callback else n_steps - done
            status, completed, detail = self._advance(todo, resume, energy_limit)
            done += completed
            self.step_count += completed
            resume = status == STATUS_REBUILD
            if resume:
                self._rebuild(sort=True)
                if len(self._p) == 0:
                    raise SimulationUnstable(f"all particles left the removal bounds by t = {self.time:.6g} s")
                continue
            if status != STATUS_DONE:
                self._raise_unstable(status, detail)
            if callback is not None and self.step_count % every == 0 and callback(self) is True:
                break
        if callback is not None and self.step_count % every != 0:
            callback(self)

    def run(self, duration: float, callback: Callable | None = None, callback_every: int | None = None) -> None:
        """Advance by ``duration`` (s), rounded to whole time steps."""
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration >= 0):
            raise ValueError(f"duration = {duration!r} must be a non-negative time in s")
        self.step(int(round(duration / self.dt)), callback, callback_every)

    def _advance(self, n_steps: int, resume: bool, energy_limit: float):
        controls = self._controls(energy_limit)
        # one work chunk per schedule entry: the threading layer hands the chunks out one by one,
        # so that ``tbb`` moves them to whichever thread is free (libgomp's static schedule deals
        # them out in equal runs either way); the results do not depend on it
        with numba.parallel_chunksize(1):
            return advance(n_steps, self.step_count, resume, self._p.bodies(), self._list, self._wall_set(),
                           self._domain(), self._prm, self._cohesive, controls)

    def _raise_unstable(self, status: int, detail: float) -> None:
        reason = {
            STATUS_NOT_FINITE: "non-finite velocities appeared",
            STATUS_OVERLAP: f"an overlap reached {detail:.3g} of the smaller radius"
                            + (" beyond the pair's adhesive equilibrium overlap" if self._cohesive else "")
                            + f" (limit max_overlap_fraction = {self.max_overlap_fraction:g})",
            STATUS_ENERGY: f"the kinetic energy grew to {detail:.3g} J, more than {self.energy_growth_limit:g} x "
                           f"the energy available at the start of the run",
        }[status]
        default = self._material.default_time_step(float(self._p.radii.min()))
        suggested = default if self._dt > 1.0001 * default else 0.5 * self._dt
        ratio = self._dt / self._material.rayleigh_time(float(self._p.radii.min()))
        speed = float(np.sqrt((self._p.velocities**2).sum(axis=1)).max())
        raise SimulationUnstable(
            f"simulation unstable at t = {self.time:.6g} s (step {self.step_count}): {reason}. "
            f"The time step dt = {self._dt:.4g} s ({ratio:.3g} x the Rayleigh time of the smallest particle) is "
            f"most likely too large: use a smaller time step, e.g. dt = {suggested:.4g} s "
            f"(Simulation(..., dt={suggested:.4g}) or sim.dt = {suggested:.4g}). If dt is already small, the "
            f"impacts are too fast for the material's stiffness (fastest particle {speed:.3g} m/s): raise "
            f"max_overlap_fraction or the Young's modulus.")

    # ---------------------------------------------------------------- checkpoints
    def get_state(self) -> dict:
        """Everything needed to continue bit-identically: flat dict of numpy arrays and scalars."""
        state: dict = {"format": STATE_FORMAT}
        for f in fields(Material):
            value = getattr(self._material, f.name)
            state[f"material_{f.name}"] = value if isinstance(value, bool) else float(value)
        state.update(box_lo=self._box.lo.copy(), box_hi=self._box.hi.copy(), periodic=self._box.periodic.copy(),
                     gravity=self._gravity.copy(), dt=np.nan if self._dt is None else self._dt,
                     skin=np.nan if self._skin is None else self._skin,
                     max_overlap_fraction=self.max_overlap_fraction, energy_growth_limit=self.energy_growth_limit,
                     time=self._time_origin, step_origin=self._step_origin, step_count=self.step_count,
                     removed_count=self.removed_count, rebuild_count=self.rebuild_count,
                     removed_by_bound_count=np.array([v[0] for v in self.removed_by_bound.values()], np.int64),
                     removed_by_bound_volume=np.array([v[1] for v in self.removed_by_bound.values()]),
                     next_id=self._next_id, removal_lo=self._removal_lo.copy(), removal_hi=self._removal_hi.copy(),
                     wall_kind=self._wall_kind.copy(), wall_geometry=self._wall_geometry.copy(),
                     wall_velocity=self._wall_velocity.copy(), wall_cohesion=self._wall_cohesion.copy(),
                     list_valid=self._list is not None, forces_valid=self._forces_valid,
                     reported_dt=self._reported_dt)
        for key, value in self._p.as_dict().items():
            state[f"particle_{key}"] = value
        if self._list is not None:
            lst = self._list
            entries = history.export_active(lst.row_start, lst.neighbours, self._p.ids, lst.spring, lst.flags,
                                            lst.radius_jkr)
        elif self._pending_history is not None:
            entries = self._pending_history
        else:
            entries = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, spring_rows(self._material))),
                       np.zeros(0, np.uint8),
                       np.zeros(0))
        for key, value in zip(("pair_id_lo", "pair_id_hi", "pair_spring", "pair_flags", "pair_radius_jkr"), entries):
            state[key] = value.copy()
        if self._list is not None:
            # the list itself, in its order: a list rebuilt on resume would hold the same pairs
            # but could order them differently (contacts first at the time of the build), and
            # the force sums would then differ in round-off
            for key in LIST_STATE_KEYS:
                state[f"list_{key}"] = getattr(self._list, key).copy()
            state["list_reach"] = float(self._list.reach)
        # the chunk count sets the order of the force sums: a resume needs the same
        state["chunks_per_thread"] = self._chunks_per_thread
        return state

    @classmethod
    def from_state(cls, state: dict, threads: int | None = None) -> "Simulation":
        """Rebuild a Simulation from ``get_state()``; continuing it is bit-identical."""
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"not an engine state (format {state.get('format')!r}, expected {STATE_FORMAT!r})")
        defaults = Material()  # a state written before a field existed holds its default
        material = Material(**{f.name: (bool if isinstance(getattr(defaults, f.name), bool) else float)(
            state.get(f"material_{f.name}", getattr(defaults, f.name))) for f in fields(Material)})
        dt = float(state["dt"])
        skin = float(state["skin"])
        sim = cls(material, box_lo=state["box_lo"], box_hi=state["box_hi"], periodic=state["periodic"],
                  dt=None if math.isnan(dt) else dt, gravity=state["gravity"], threads=threads,
                  skin=None if math.isnan(skin) else skin,
                  max_overlap_fraction=float(state["max_overlap_fraction"]),
                  energy_growth_limit=float(state["energy_growth_limit"]))
        sim._chunks_per_thread = int(state.get("chunks_per_thread", 1))  # set before the list is installed
        sim.step_count = int(state["step_count"])
        sim._time_origin = float(state["time"])
        sim._step_origin = int(state.get("step_origin", sim.step_count))
        if "removed_by_bound_count" in state:
            for key, n, v in zip(sim.removed_by_bound, state["removed_by_bound_count"],
                                 state["removed_by_bound_volume"]):
                sim.removed_by_bound[key] = [int(n), float(v)]
        sim.removed_count = int(state["removed_count"])
        sim.rebuild_count = int(state["rebuild_count"]) - (1 if bool(state["list_valid"]) else 0)
        sim._next_id = int(state["next_id"])
        sim._removal_lo = np.array(state["removal_lo"], dtype=np.float64)
        sim._removal_hi = np.array(state["removal_hi"], dtype=np.float64)
        sim._wall_kind = np.array(state["wall_kind"], dtype=np.int64)
        sim._wall_geometry = np.array(state["wall_geometry"], dtype=np.float64).reshape(-1, 3)
        sim._wall_velocity = np.array(state["wall_velocity"], dtype=np.float64)
        sim._wall_cohesion = np.array(state["wall_cohesion"], dtype=np.bool_)
        sim._walls = sim.walls
        sim._p = ParticleArrays.from_dict({k[len("particle_"):]: v for k, v in state.items()
                                           if k.startswith("particle_")})
        sim._pending_history = tuple(np.ascontiguousarray(state[k]) for k in
                                     ("pair_id_lo", "pair_id_hi", "pair_spring", "pair_flags", "pair_radius_jkr"))
        sim._reported_dt = bool(state["reported_dt"])
        if bool(state["list_valid"]) and len(sim._p):
            if "list_row_start" in state:
                sim._pending_history = None
                sim._install_list({key: np.ascontiguousarray(state[f"list_{key}"]) for key in LIST_STATE_KEYS},
                                  float(state["list_reach"]))
                sim.rebuild_count += 1
            else:  # a state written before the list was stored
                sim._rebuild(sort=False)
        sim._forces_valid = bool(state["forces_valid"])
        return sim
