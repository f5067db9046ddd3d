"""Velocity-Verlet time stepping (SPEC 2.6) and the stability guard.

``advance`` is a serial ``@njit`` step loop calling two parallel kernels per step, so
Python is not involved per step: ``pair_forces``, then ``finish_step`` (per particle:
total force, second half kick, and the next step's first half kick and drift). It returns
early when the Verlet list must be rebuilt (a particle moved more than half the skin, or
left the removal bounds) or when the stability guard trips; the ``Simulation`` handles
both and resumes. Within ``advance`` the positions live only in the packed ``kin`` array.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from powderbed.engine.forces import (
    blade_step,
    buffered_force,
    every_particle_a_candidate,
    list_wall_candidates,
    near_a_wall,
    pair_forces,
    wall_forces_on,
)
from powderbed.engine.laws import P_MU_ROLL, P_TWIST
from powderbed.engine.structures import Bodies, Domain, PairList, WallSet
from powderbed.engine.walls import KIND_BLADE

STATUS_DONE = 0
STATUS_REBUILD = 1
STATUS_NOT_FINITE = 2
STATUS_OVERLAP = 3
STATUS_ENERGY = 4

#: kinetic energy is checked every this many steps
ENERGY_CHECK_EVERY = 100


class SimulationUnstable(RuntimeError):
    """The integration became unstable; the message names the likely fix (smaller dt)."""


@njit(cache=True, inline="always")
def _drift_axis(i, d, velocities, omegas, a, b, dt, periodic, lo, length, reference, removal_lo, removal_hi, kin):
    """Kick by velocity increment a and angular increment b, drift along axis d (the
    position is kept in ``kin`` only; ``advance`` copies it to ``positions`` on return).

    ``periodic`` (1 if axis d is periodic), ``lo``, ``length`` (m): the box along d;
    ``removal_lo``, ``removal_hi`` (m): the removal bounds along d (scalars, so that the
    loops keep them in registers instead of reloading them per particle).
    Returns (squared displacement since the last rebuild along d, 1 if outside removal).
    """
    v = velocities[i, d] + a
    velocities[i, d] = v
    kin[i, 4 + d] = v + a
    w = omegas[i, d] + b
    omegas[i, d] = w
    kin[i, 7 + d] = w + b
    x = kin[i, d] + dt * v
    dx = x - reference[i, d]
    if periodic:
        if x >= lo + length:
            x -= length
        elif x < lo:
            x += length
        if dx > 0.5 * length:
            dx -= length
        elif dx < -0.5 * length:
            dx += length
    kin[i, d] = x
    return dx * dx, 1 if (x < removal_lo or x > removal_hi) else 0


@njit(cache=True, parallel=True)
def kick_drift(velocities, omegas, force, torque, inv_mass, inv_inertia, dt, periodic, box_lo,
               box_len, reference, half_skin, removal_lo, removal_hi, part_bounds, flags_out, kin):
    """v += dt/2 F/m, w += dt/2 T/I, x += dt v (wrapped into periodic axes, in ``kin``) for all particles.

    ``flags_out[c]`` = 1 if a particle of chunk c moved more than half the skin since the
    last rebuild or left the removal box [removal_lo, removal_hi].
    """
    limit2 = half_skin * half_skin
    half = 0.5 * dt
    px, py, pz = 1 if periodic[0] else 0, 1 if periodic[1] else 0, 1 if periodic[2] else 0
    lox, loy, loz = box_lo[0], box_lo[1], box_lo[2]
    lenx, leny, lenz = box_len[0], box_len[1], box_len[2]
    rlx, rly, rlz = removal_lo[0], removal_lo[1], removal_lo[2]
    rhx, rhy, rhz = removal_hi[0], removal_hi[1], removal_hi[2]
    for c in prange(part_bounds.shape[0] - 1):
        flag = 0
        for i in range(part_bounds[c], part_bounds[c + 1]):
            im = inv_mass[i]
            ii = inv_inertia[i]
            m0, out0 = _drift_axis(i, 0, velocities, omegas, half * (force[i, 0] * im), half * (torque[i, 0] * ii), dt,
                                   px, lox, lenx, reference, rlx, rhx, kin)
            m1, out1 = _drift_axis(i, 1, velocities, omegas, half * (force[i, 1] * im), half * (torque[i, 1] * ii), dt,
                                   py, loy, leny, reference, rly, rhy, kin)
            m2, out2 = _drift_axis(i, 2, velocities, omegas, half * (force[i, 2] * im), half * (torque[i, 2] * ii), dt,
                                   pz, loz, lenz, reference, rlz, rhz, kin)
            if m0 + m1 + m2 > limit2 or out0 + out1 + out2 > 0:
                flag = 1
        flags_out[c] = flag


@njit(cache=True, parallel=True)
def finish_step(velocities, omegas, kin, masses, inertia, inv_mass, inv_inertia, force, torque, buf,
                spans, gravity, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                wall_spring, wall_flags, wall_radius_jkr, prm, cohesive, reach_extra, dt, kick_dt, start_next,
                with_energy, periodic, box_lo, box_len, reference, half_skin, removal_lo, removal_hi, part_bounds,
                wall_candidates, candidate_counts, worst_wall, bad_out, flags_out, energy_out):
    """Per particle: total force and torque, v += kick_dt/2 F/m (the step's second half kick)
    and, with ``start_next``, the next step's first half kick and drift. ``force`` and
    ``torque`` are stored only at the end of a step without ``start_next`` (they are needed
    only for the first half kick of the next call).

    ``cohesive``: the material is cohesive (else no wall applies JKR / van der Waals,
    whatever ``wall_cohesive`` says).

    ``wall_candidates[part_bounds[c]:][:candidate_counts[c]]``: chunk c's particles that may be
    ``near_a_wall`` (``forces.list_wall_candidates``; ``every_particle_a_candidate`` for all).

    Per chunk c: ``worst_wall[c]`` largest wall overlap / R, ``bad_out[c]`` 1 on a
    non-finite velocity, ``flags_out[c]`` 1 if a rebuild is needed, ``energy_out[c]`` (with
    ``with_energy``, else untouched) the kinetic energy (J) at the end of the step.
    """
    half = 0.5 * kick_dt
    half_next = 0.5 * dt
    resist = prm[P_MU_ROLL] > 0.0 or prm[P_TWIST] > 0.0
    limit2 = half_skin * half_skin
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    px, py, pz = 1 if periodic[0] else 0, 1 if periodic[1] else 0, 1 if periodic[2] else 0
    lox, loy, loz = box_lo[0], box_lo[1], box_lo[2]
    lenx, leny, lenz = box_len[0], box_len[1], box_len[2]
    rlx, rly, rlz = removal_lo[0], removal_lo[1], removal_lo[2]
    rhx, rhy, rhz = removal_hi[0], removal_hi[1], removal_hi[2]
    has_walls = wall_kind.shape[0] > 0
    wall_reach = reach_extra if cohesive else 0.0
    for c in prange(part_bounds.shape[0] - 1):
        worst = 0.0
        bad = 0
        flag = 0
        energy = 0.0
        lo = part_bounds[c]
        hi = part_bounds[c + 1]
        # The walls first, in a pass of their own over the chunk's particles near a wall (about 8 % of a
        # spreading run's): with the wall code inside the loop below, every particle paid for it
        # (docs/engine.md, "The walls in a pass of their own"). The others get +0.0 from the walls
        # there, as ``wall_forces_on`` gives them, so the sums keep their bits.
        # Only the chunk's candidates are tested (listed once per list build, or when a blade has moved
        # farther than the margin they were listed with; docs/engine.md, "The particles near a wall listed
        # at the list build"): the same list, in the same order, as a test of every particle.
        near = np.empty(hi - lo if has_walls else 0, dtype=np.int64)
        n_near = 0
        if has_walls:
            for k in range(lo, lo + candidate_counts[c]):
                i = wall_candidates[k]
                if near_a_wall(i, kin, wall_kind, wall_geometry, wall_flags, wall_reach):
                    near[n_near] = i
                    n_near += 1
        wall_sums = np.empty((n_near, 7))
        for k in range(n_near):
            # the cohesion switch is a compile-time constant of each inlined copy, as in
            # ``pair_forces``: the non-cohesive copy carries no JKR code
            # (rolling / twisting resistance likewise in the cohesive copies; in the dry one it is
            # read at run time, which leaves its code as it was: measured bit-identical)
            i = near[k]
            if cohesive:
                if resist:
                    gx_, gy_, gz_, tx_, ty_, tz_, w_ = wall_forces_on(
                        i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags,
                        wall_radius_jkr, prm, True, reach_extra, dt, True)
                else:
                    gx_, gy_, gz_, tx_, ty_, tz_, w_ = wall_forces_on(
                        i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags,
                        wall_radius_jkr, prm, True, reach_extra, dt, False)
            else:
                gx_, gy_, gz_, tx_, ty_, tz_, w_ = wall_forces_on(
                    i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags,
                    wall_radius_jkr, prm, False, 0.0, dt, resist)
            wall_sums[k, 0] = gx_
            wall_sums[k, 1] = gy_
            wall_sums[k, 2] = gz_
            wall_sums[k, 3] = tx_
            wall_sums[k, 4] = ty_
            wall_sums[k, 5] = tz_
            wall_sums[k, 6] = w_
        nxt = 0  # the next of the chunk's particles near a wall
        for i in range(lo, hi):
            fx, fy, fz, qx, qy, qz = buffered_force(i, buf, spans)
            if has_walls:
                if nxt < n_near and near[nxt] == i:
                    fx += wall_sums[nxt, 0]
                    fy += wall_sums[nxt, 1]
                    fz += wall_sums[nxt, 2]
                    qx += wall_sums[nxt, 3]
                    qy += wall_sums[nxt, 4]
                    qz += wall_sums[nxt, 5]
                    if wall_sums[nxt, 6] > worst:
                        worst = wall_sums[nxt, 6]
                    nxt += 1
                else:
                    fx += 0.0
                    fy += 0.0
                    fz += 0.0
                    qx += 0.0
                    qy += 0.0
                    qz += 0.0
            # total force with gravity (N), as stored for ``kick_drift`` (the same arithmetic,
            # so that a run continued from a state is bit-identical)
            m = masses[i]
            fx += m * gx
            fy += m * gy
            fz += m * gz
            im = inv_mass[i]
            ii = inv_inertia[i]
            ax = fx * im
            ay = fy * im
            az = fz * im
            bx = qx * ii
            by = qy * ii
            bz = qz * ii
            vx = velocities[i, 0] + half * ax
            vy = velocities[i, 1] + half * ay
            vz = velocities[i, 2] + half * az
            wx = omegas[i, 0] + half * bx
            wy = omegas[i, 1] + half * by
            wz = omegas[i, 2] + half * bz
            if not math.isfinite(vx + vy + vz + wx + wy + wz):
                bad = 1
            if with_energy:
                energy += 0.5 * (masses[i] * (vx * vx + vy * vy + vz * vz) + inertia[i] * (wx * wx + wy * wy + wz * wz))
            velocities[i, 0] = vx
            velocities[i, 1] = vy
            velocities[i, 2] = vz
            omegas[i, 0] = wx
            omegas[i, 1] = wy
            omegas[i, 2] = wz
            if start_next:
                m0, out0 = _drift_axis(i, 0, velocities, omegas, half_next * ax, half_next * bx, dt, px, lox, lenx,
                                       reference, rlx, rhx, kin)
                m1, out1 = _drift_axis(i, 1, velocities, omegas, half_next * ay, half_next * by, dt, py, loy, leny,
                                       reference, rly, rhy, kin)
                m2, out2 = _drift_axis(i, 2, velocities, omegas, half_next * az, half_next * bz, dt, pz, loz, lenz,
                                       reference, rlz, rhz, kin)
                if m0 + m1 + m2 > limit2 or out0 + out1 + out2 > 0:
                    flag = 1
            else:
                force[i, 0] = fx
                force[i, 1] = fy
                force[i, 2] = fz
                torque[i, 0] = qx
                torque[i, 1] = qy
                torque[i, 2] = qz
        worst_wall[c] = worst
        bad_out[c] = bad
        flags_out[c] = flag
        if with_energy:
            energy_out[c] = energy


@njit(cache=True)
def kinetic_energy(velocities, omegas, masses, inertia):
    """Translational + rotational kinetic energy (J)."""
    e = 0.0
    for i in range(masses.shape[0]):
        v2 = velocities[i, 0] ** 2 + velocities[i, 1] ** 2 + velocities[i, 2] ** 2
        w2 = omegas[i, 0] ** 2 + omegas[i, 1] ** 2 + omegas[i, 2] ** 2
        e += 0.5 * (masses[i] * v2 + inertia[i] * w2)
    return e


@njit(cache=True)
def _move_blades(wall_kind, wall_geometry, wall_velocity, dt):
    for w in range(wall_kind.shape[0]):
        if wall_kind[w] == KIND_BLADE:
            wall_geometry[w, 0] += dt * wall_velocity[w]


@njit(cache=True)
def _fill_kinematics(positions, radii, velocities, omegas, kin):
    for i in range(positions.shape[0]):
        for d in range(3):
            kin[i, d] = positions[i, d]
            kin[i, 4 + d] = velocities[i, d]
            kin[i, 7 + d] = omegas[i, d]
        kin[i, 3] = radii[i]


def compute_forces(bodies: Bodies, radii, pairs: PairList, walls: WallSet, domain: Domain, prm, cohesive,
                   overlap_limit):
    """Forces and torques at the current state, contact history not advanced (dt = 0).

    Returns the largest overlap / radius met. (A Python function: the two kernels are then
    compiled once, for this call and for ``advance``, instead of a second time inside it.)
    """
    b, q, w, g = bodies, pairs, walls, domain
    n_chunks = q.part_bounds.shape[0] - 1
    worst_pair = np.zeros(q.bounds.shape[0] - 1)
    worst_wall = np.zeros(n_chunks)
    unused = np.zeros(n_chunks, dtype=np.int64)
    _fill_kinematics(b.positions, radii, b.velocities, b.omegas, b.kinematics)
    pair_forces(b.kinematics, q.row_start, q.neighbours, q.owner, q.spring, q.flags, q.radius_jkr, q.bounds, q.buf,
                q.scratch, q.gathered, prm, cohesive, q.reach, 0.0, g.periodic, g.lengths, overlap_limit, worst_pair)
    # no kick (kick_dt = 0) and no drift: the removal bounds and skin are not consulted
    finish_step(b.velocities, b.omegas, b.kinematics, b.masses, b.inertia, b.inv_mass, b.inv_inertia, b.force,
                b.torque, q.buf, q.spans, g.gravity, w.kind, w.geometry, w.velocity, w.cohesive, b.wall_spring,
                b.wall_flags, b.wall_radius_jkr, prm, cohesive, q.reach, 0.0, 0.0, False, False, g.periodic, g.lo,
                g.lengths, b.reference, np.inf, g.lo, g.lo, q.part_bounds, *every_particle_a_candidate(q.part_bounds),
                worst_wall, unused, unused,
                np.zeros(n_chunks))
    return max(worst_pair.max(), worst_wall.max())


@njit(cache=True)
def list_near_wall_candidates(b, q, w, g, cohesive, c, candidates, counts):
    """``forces.list_wall_candidates`` for the named structures (b: Bodies, q: PairList, w: WallSet,
    g: Domain, c: StepControls) at their current state, into ``candidates`` and ``counts``."""
    list_wall_candidates(b.kinematics, b.reference, q.part_bounds, w.kind, w.geometry, b.wall_flags,
                         q.reach if cohesive else 0.0, c.half_skin, c.blade_travel, g.periodic, candidates, counts)


@njit(cache=True)
def _advance_steps(n_steps, step_offset, resume_after_drift, b, q, w, g, prm, cohesive, c):
    """``advance`` without copying the positions out of ``kin``: the named structures
    (b: Bodies, q: PairList, w: WallSet, g: Domain, c: StepControls) unpacked into the kernels."""
    kin = b.kinematics
    dt = c.dt
    n_chunks = q.part_bounds.shape[0] - 1
    flags_out = np.zeros(n_chunks, dtype=np.int64)
    bad_out = np.zeros(n_chunks, dtype=np.int64)
    energy_out = np.zeros(n_chunks)
    worst_pair = np.zeros(q.bounds.shape[0] - 1)
    worst_wall = np.zeros(n_chunks)
    candidates = np.empty(kin.shape[0], dtype=np.int64)
    counts = np.zeros(n_chunks, dtype=np.int64)
    listed = False  # the particles that may be near a wall (``list_wall_candidates``)
    travel = 0.0  # of the blades since they were listed (m)
    if n_steps == 0:
        return STATUS_DONE, 0, 0.0
    if not resume_after_drift:
        kick_drift(b.velocities, b.omegas, b.force, b.torque, b.inv_mass, b.inv_inertia, dt, g.periodic, g.lo,
                   g.lengths, b.reference, c.half_skin, g.removal_lo, g.removal_hi, q.part_bounds, flags_out, kin)
        _move_blades(w.kind, w.geometry, w.velocity, dt)
        if flags_out.max() > 0:
            return STATUS_REBUILD, 0, 0.0
    for step in range(n_steps):
        if not listed or travel > c.blade_travel:
            list_near_wall_candidates(b, q, w, g, cohesive, c, candidates, counts)
            listed = True
            travel = 0.0
        pair_forces(kin, q.row_start, q.neighbours, q.owner, q.spring, q.flags, q.radius_jkr, q.bounds, q.buf,
                    q.scratch, q.gathered, prm, cohesive, q.reach, dt, g.periodic, g.lengths, c.overlap_limit, worst_pair)
        start_next = step < n_steps - 1
        check_energy = (step_offset + step + 1) % ENERGY_CHECK_EVERY == 0
        finish_step(b.velocities, b.omegas, kin, b.masses, b.inertia, b.inv_mass, b.inv_inertia, b.force, b.torque,
                    q.buf, q.spans, g.gravity, w.kind, w.geometry, w.velocity, w.cohesive, b.wall_spring,
                    b.wall_flags, b.wall_radius_jkr, prm, cohesive, q.reach, dt, dt, start_next, check_energy,
                    g.periodic, g.lo, g.lengths, b.reference, c.half_skin, g.removal_lo, g.removal_hi,
                    q.part_bounds, candidates, counts, worst_wall, bad_out, flags_out, energy_out)
        if bad_out.max() > 0:
            return STATUS_NOT_FINITE, step + 1, 0.0
        worst = max(worst_pair.max(), worst_wall.max())
        if worst > c.overlap_limit:
            return STATUS_OVERLAP, step + 1, worst
        if check_energy:
            e = energy_out.sum()
            if e > c.energy_limit:
                return STATUS_ENERGY, step + 1, e
        if start_next:
            _move_blades(w.kind, w.geometry, w.velocity, dt)
            travel += blade_step(w.kind, w.velocity, dt)
            if flags_out.max() > 0:
                return STATUS_REBUILD, step + 1, 0.0
    return STATUS_DONE, n_steps, 0.0


@njit(cache=True)
def advance(n_steps, step_offset, resume_after_drift, bodies, pairs, walls, domain, prm, cohesive, controls):
    """Run up to ``n_steps`` velocity-Verlet steps.

    ``bodies``: :class:`Bodies`; ``pairs``: :class:`PairList`; ``walls``: :class:`WallSet`;
    ``domain``: :class:`Domain`; ``prm``: ``laws.law_parameters``; ``cohesive``: JKR and
    van der Waals on; ``controls``: :class:`StepControls` (dt and the guards).
    ``step_offset``: steps completed before this call (for the periodic energy check).
    Returns (status, steps completed, detail): detail is the overlap ratio (STATUS_OVERLAP)
    or the kinetic energy (STATUS_ENERGY). On STATUS_REBUILD the next step's kick and drift
    are done; call again with ``resume_after_drift`` after the rebuild. The steps move the
    positions in ``bodies.kinematics`` (one array less to stream per step);
    ``bodies.positions`` receives them at the end.
    """
    result = _advance_steps(n_steps, step_offset, resume_after_drift, bodies, pairs, walls, domain, prm, cohesive,
                            controls)
    positions, kin = bodies.positions, bodies.kinematics
    for i in range(positions.shape[0]):
        for d in range(3):
            positions[i, d] = kin[i, d]
    return result
