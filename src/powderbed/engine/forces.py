"""Parallel force kernels: particle pairs and walls, both calling ``laws.contact_force``.

The pair kernel walks the half Verlet list in chunks of rows (one per thread, balanced
by pair count); each chunk writes only its own force/torque buffer, so there are no
data races and no atomics. It copies a block's pair kinematics into a work array, runs the
contact law over the block's pairs in a loop that LLVM vectorises (SIMD over pairs), then adds
the results to the rows and their partners; with
cohesion the block loop takes two Newton steps for the JKR radius and the pairs these do not
settle (new necks, the fold) go through the scalar law, to the same bits as the row-by-row
loop. With rolling or twisting resistance it goes row by row (scalar). ``buffered_force`` sums a
particle's buffer entries and ``wall_forces_on`` gives its wall contacts (both called by the integrator's
per-particle kernel, which adds gravity; it calls ``wall_forces_on`` only for the particles ``near_a_wall``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from powderbed.engine.laws import (
    P_MU_ROLL,
    P_OVERLAP_LIMIT,
    P_TWIST,
    contact_force,
    damping_cap,
    overlap_beyond_equilibrium,
    resistance_torque,
    wall_damping_cap,
)
from powderbed.engine.neighbours import minimum_image
from powderbed.engine.walls import KIND_BLADE, may_touch, wall_contact

# No fast-math: with it (nsz, arcp, contract, afn, reassoc) a kernel compiled in the running
# process and the same kernel loaded from numba's on-disk cache computed different last bits
# (LLVM contracts and reassociates differently when it sees the callees' IR), so a run started
# on a cold cache and resumed on a warm one diverged (docs/engine.md, "Reproducibility").
# IEEE arithmetic leaves LLVM no such choice; the pair loop still vectorises.
FAST = False


#: pairs per block of the vectorised (non-cohesive) pair loop
PAIR_BLOCK = 256
#: fields of the per-pair results the vectorised loops leave in ``scratch``: force on i
#: (3), n x F_t (3), the lever arms arm_i and arm_j (m), the overlap (m), and (cohesive loop)
#: 1 where the pair must be evaluated again by the scalar law
SCRATCH_FIELDS = 10
#: fields of each pair's geometry and kinematics that the vectorised loops first copy, by index, into
#: ``gathered`` (``_gather_block``): d = x_i - x_j by minimum image (3), R_i, R_j, v_i - v_j (3),
#: omega_i (3), omega_j (3). The law's loop then loads with unit stride only, so LLVM vectorises it
#: on every AVX2 target, also those whose cost model has no fast gathers (AMD Zen 2 and 3), where a
#: loop that gathers from ``kin`` itself stays scalar (docs/engine.md, "Keeping the pair loop vectorised").
GATHER_FIELDS = 14


def scratch_width(row_start) -> int:
    """Width of the per-chunk scratch of ``pair_forces``: a block holds PAIR_BLOCK pairs or one longer row."""
    lengths = row_start[1:] - row_start[:-1]
    return max(PAIR_BLOCK, int(lengths.max()) if lengths.size else 0)


@njit(cache=True, fastmath=FAST, error_model="numpy", forceinline=True)
def dry_contact_force(nx, ny, nz, xi, vx, vy, vz, r_eff, prm, dt, sx, sy, sz, flags, damp_cap):
    """``laws.contact_force`` without cohesion (same arguments and results, less the JKR radius).

    A function of its own that LLVM inlines (``forceinline``), not numba (``inline``): a
    numba-level inline of a tuple-returning function makes the parfor lowering assume the
    arrays may alias, and without ``noalias`` LLVM cannot vectorise the pair loop. The
    numpy error model leaves no exception exit in the loop (a division by zero gives inf,
    which the stability guard reports).
    """
    fx, fy, fz, tx, ty, tz, sx, sy, sz, flags, _ = contact_force(nx, ny, nz, xi, vx, vy, vz, r_eff, False, prm, dt,
                                                                 sx, sy, sz, flags, 0.0, damp_cap)
    return fx, fy, fz, tx, ty, tz, sx, sy, sz, flags


@njit(cache=True, inline="always")
def _block_end(r, row_hi, row_start):
    """End (exclusive) of the block of whole rows from row r: as many rows below row_hi as hold
    at most PAIR_BLOCK pairs together (at least one row, however long)."""
    r_end = r + 1
    k0 = row_start[r]
    while r_end < row_hi and row_start[r_end + 1] - k0 <= PAIR_BLOCK:
        r_end += 1
    return r_end


@njit(cache=True, fastmath=FAST, inline="always")
def _gather_block(c, k0, count, owner, neighbours, kin, lx, ly, lz, px, py, pz, gathered):
    """Copy the kinematics of list entries k0 <= k < k0 + count into gathered[c] (GATHER_FIELDS rows;
    the same arithmetic as the scalar law's, so the results keep their bits): the scalar first
    half of the vectorised pair loops."""
    for q in range(count):
        k = k0 + q
        i = owner[k]
        j = neighbours[k]
        gathered[c, 0, q] = minimum_image(kin[i, 0] - kin[j, 0], lx, px)
        gathered[c, 1, q] = minimum_image(kin[i, 1] - kin[j, 1], ly, py)
        gathered[c, 2, q] = minimum_image(kin[i, 2] - kin[j, 2], lz, pz)
        gathered[c, 3, q] = kin[i, 3]
        gathered[c, 4, q] = kin[j, 3]
        gathered[c, 5, q] = kin[i, 4] - kin[j, 4]
        gathered[c, 6, q] = kin[i, 5] - kin[j, 5]
        gathered[c, 7, q] = kin[i, 6] - kin[j, 6]
        gathered[c, 8, q] = kin[i, 7]
        gathered[c, 9, q] = kin[i, 8]
        gathered[c, 10, q] = kin[i, 9]
        gathered[c, 11, q] = kin[j, 7]
        gathered[c, 12, q] = kin[j, 8]
        gathered[c, 13, q] = kin[j, 9]


@njit(cache=True, fastmath=FAST, inline="always")
def _scatter_block(c, r, r_end, k0, row_start, neighbours, scratch, buf):
    """Add a block's per-pair results (scratch[c], rows r <= i < r_end, list entries from k0) to the
    rows i and, with the opposite sign, to their partners j in buf[c]: the scalar second half of
    the vectorised pair loops. Torque on i: (-arm_i n) x F_t; on j: (arm_j n) x (-F_t)."""
    for i in range(r, r_end):
        fix = 0.0
        fiy = 0.0
        fiz = 0.0
        tix = 0.0
        tiy = 0.0
        tiz = 0.0
        for k in range(row_start[i], row_start[i + 1]):
            q = k - k0
            j = neighbours[k]
            fx = scratch[c, 0, q]
            fy = scratch[c, 1, q]
            fz = scratch[c, 2, q]
            cx = scratch[c, 3, q]
            cy = scratch[c, 4, q]
            cz = scratch[c, 5, q]
            arm_i = scratch[c, 6, q]
            arm_j = scratch[c, 7, q]
            fix += fx
            fiy += fy
            fiz += fz
            tix -= arm_i * cx
            tiy -= arm_i * cy
            tiz -= arm_i * cz
            buf[c, j, 0] -= fx
            buf[c, j, 1] -= fy
            buf[c, j, 2] -= fz
            buf[c, j, 3] -= arm_j * cx
            buf[c, j, 4] -= arm_j * cy
            buf[c, j, 5] -= arm_j * cz
        buf[c, i, 0] += fix
        buf[c, i, 1] += fiy
        buf[c, i, 2] += fiz
        buf[c, i, 3] += tix
        buf[c, i, 4] += tiy
        buf[c, i, 5] += tiz


@njit(cache=True, fastmath=FAST, error_model="numpy", forceinline=True)
def cohesive_contact_force(nx, ny, nz, xi, vx, vy, vz, r_eff, prm, dt, sx, sy, sz, flags, a_prev, damp_cap):
    """``laws.contact_force`` with cohesion and the two-step JKR radius, for the vectorised cohesive
    loop (inlined by LLVM, as ``dry_contact_force``); a = -1 marks a pair to evaluate again."""
    return contact_force(nx, ny, nz, xi, vx, vy, vz, r_eff, True, prm, dt, sx, sy, sz, flags, a_prev, damp_cap,
                         True)


@njit(cache=True, fastmath=FAST)
def _cohesive_pair(k, i, j, kin, spring, flags, radius_jkr, prm, reach_extra, dt, px, py, pz, lx, ly, lz, scratch,
                   c, q):
    """One list entry k (row i, partner j) by the scalar cohesive law, exactly as ``_pair_rows``
    evaluates it (the same arithmetic), history updated; its results go to scratch[c, :9, q] (force
    on i (3), n x F_t (3), arm_i, arm_j, overlap; zeros beyond reach). A call, not inlined: it is
    rare, and a tuple in the block loop's body would keep that loop from vectorising."""
    ri = kin[i, 3]
    dx = minimum_image(kin[i, 0] - kin[j, 0], lx, px)
    dy = minimum_image(kin[i, 1] - kin[j, 1], ly, py)
    dz = minimum_image(kin[i, 2] - kin[j, 2], lz, pz)
    rj = kin[j, 3]
    r_sum = ri + rj
    reach = r_sum + reach_extra
    d2 = dx * dx + dy * dy + dz * dz
    if d2 >= reach * reach:
        if flags[k] != 0:
            flags[k] = 0
            for d in range(spring.shape[0]):
                spring[d, k] = 0.0
            radius_jkr[k] = 0.0
        for d in range(8):
            scratch[c, d, q] = 0.0
        scratch[c, 8, q] = r_sum - math.sqrt(d2)
        return
    dist = math.sqrt(d2)
    # one division for 1 / |d| and R* = R_i R_j / (R_i + R_j), as the vectorised loops
    w = 1.0 / (dist * r_sum)
    inv = r_sum * w
    nx = dx * inv
    ny = dy * inv
    nz = dz * inv
    overlap = r_sum - dist
    arm_i = ri - 0.5 * overlap
    arm_j = rj - 0.5 * overlap
    wx = arm_i * kin[i, 7] + arm_j * kin[j, 7]
    wy = arm_i * kin[i, 8] + arm_j * kin[j, 8]
    wz = arm_i * kin[i, 9] + arm_j * kin[j, 9]
    vx = kin[i, 4] - kin[j, 4] - (wy * nz - wz * ny)
    vy = kin[i, 5] - kin[j, 5] - (wz * nx - wx * nz)
    vz = kin[i, 6] - kin[j, 6] - (wx * ny - wy * nx)
    r_eff = ri * rj * dist * w
    cap = damping_cap(prm, ri * ri * ri, rj * rj * rj)
    (fx, fy, fz, tx, ty, tz, sx, sy, sz, fl, a) = contact_force(
        nx, ny, nz, overlap, vx, vy, vz, r_eff, True, prm, dt, spring[0, k], spring[1, k], spring[2, k], flags[k],
        radius_jkr[k], cap)
    spring[0, k] = sx
    spring[1, k] = sy
    spring[2, k] = sz
    flags[k] = fl
    radius_jkr[k] = a
    scratch[c, 0, q] = fx
    scratch[c, 1, q] = fy
    scratch[c, 2, q] = fz
    scratch[c, 3, q] = ny * tz - nz * ty
    scratch[c, 4, q] = nz * tx - nx * tz
    scratch[c, 5, q] = nx * ty - ny * tx
    scratch[c, 6, q] = arm_i
    scratch[c, 7, q] = arm_j
    scratch[c, 8, q] = overlap


@njit(cache=True, parallel=True, fastmath=FAST, error_model="numpy")
def pair_forces(kin, row_start, neighbours, owner, spring, flags, radius_jkr, bounds, buf, scratch, gathered, prm,
                cohesive, reach_extra, dt, periodic, box_len, overlap_limit, worst_overlap):
    """Pair contact forces added to per-chunk buffers ``buf`` (chunks, N, 6): force (N), torque (N m).

    ``buf`` must be zero on entry within each chunk's spans (``buffered_force`` clears the
    entries it reads, so no separate pass over the buffers is needed).

    ``kin``: (N, KIN_COLUMNS) kinematics (see ``state.ParticleArrays.kinematics``): one
    cache line or two per neighbour instead of one per array. ``owner[p]``: the row
    (particle i) of list entry p. ``spring``: (3, P) tangential springs (m).
    ``scratch``: (chunks, SCRATCH_FIELDS, >= scratch_width) and ``gathered``: (chunks, GATHER_FIELDS,
    >= scratch_width) work space.

    ``reach_extra``: interaction range beyond contact (m): max(D_max, the JKR pull-off distance
    xi_t of the largest pair) when cohesive, else 0.
    ``worst_overlap[c]`` receives the largest xi / min(R_i, R_j) above ``overlap_limit``
    met by chunk c (0 if none); with cohesion xi is counted beyond the pair's adhesive
    equilibrium overlap (``laws.overlap_beyond_equilibrium``).
    """
    px = 1 if periodic[0] else 0
    py = 1 if periodic[1] else 0
    pz = 1 if periodic[2] else 0
    lx, ly, lz = box_len[0], box_len[1], box_len[2]
    # Rolling / twisting resistance (``spring`` then has RESISTANCE_SPRING_ROWS rows) goes through
    # the scalar row loop too, so that the vectorised loop below never carries its code; like
    # cohesion it is a constant of each inlined copy, so the copies without it are the code of before.
    if cohesive:
        # with rolling / twisting resistance row by row (scalar); else the vectorised cohesive blocks
        if prm[P_MU_ROLL] > 0.0 or prm[P_TWIST] > 0.0:
            for c in prange(bounds.shape[0] - 1):
                worst_overlap[c] = _pair_rows(bounds[c], bounds[c + 1], kin, row_start, neighbours, spring, flags,
                                              radius_jkr, buf[c], prm, True, reach_extra, dt, px, py, pz, lx, ly,
                                              lz, overlap_limit, True)
        else:
            _cohesive_blocks(kin, row_start, neighbours, owner, spring, flags, radius_jkr, bounds, buf, scratch,
                             gathered, prm, reach_extra, dt, px, py, pz, lx, ly, lz, overlap_limit, worst_overlap)
        return
    if prm[P_MU_ROLL] > 0.0 or prm[P_TWIST] > 0.0:
        for c in prange(bounds.shape[0] - 1):
            worst_overlap[c] = _pair_rows(bounds[c], bounds[c + 1], kin, row_start, neighbours, spring, flags,
                                          radius_jkr, buf[c], prm, False, reach_extra, dt, px, py, pz, lx, ly,
                                          lz, overlap_limit, True)
        return
    # Non-cohesive: blocks of whole rows (about PAIR_BLOCK pairs); a scalar loop copies the
    # pairs' kinematics into gathered[c], the contact law runs over the block's pairs in one
    # branch-free loop that LLVM vectorises (unit-stride loads only), leaving the results in
    # scratch[c]; a scalar loop then adds them to the rows' and partners' buffer entries.
    # LLVM vectorises the law's loop only
    # while the parfor gets ``noalias`` arrays, i.e. while this prange body makes no array,
    # bool or tuple variable that the parfor alias analysis counts as an alias: no array
    # views or slices (index buf / scratch / gathered in full), no bool variables, no numba-inlined
    # function returning a tuple (hence ``dry_contact_force``), unsigned per-pair indices
    # (no negative-index wrap-around, so the history is read and written with unit stride).
    for c in prange(bounds.shape[0] - 1):
        worst = 0.0
        r = bounds[c]
        row_hi = bounds[c + 1]
        while r < row_hi:
            k0 = row_start[r]
            r_end = _block_end(r, row_hi, row_start)
            base = np.uint64(k0)
            deep = 0
            count = row_start[r_end] - k0
            _gather_block(c, k0, count, owner, neighbours, kin, lx, ly, lz, px, py, pz, gathered)
            for q in range(count):
                k = base + np.uint64(q)
                qu = np.uint64(q)
                dx = gathered[c, 0, qu]
                dy = gathered[c, 1, qu]
                dz = gathered[c, 2, qu]
                ri = gathered[c, 3, qu]
                rj = gathered[c, 4, qu]
                r_sum = ri + rj
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                # one division for 1 / |d| and R* = R_i R_j / (R_i + R_j)
                w = 1.0 / (dist * r_sum)
                inv = r_sum * w
                nx = dx * inv
                ny = dy * inv
                nz = dz * inv
                overlap = r_sum - dist
                arm_i = ri - 0.5 * overlap
                arm_j = rj - 0.5 * overlap
                # relative velocity at the contact point: v_i - v_j - (arm_i w_i + arm_j w_j) x n
                wx = arm_i * gathered[c, 8, qu] + arm_j * gathered[c, 11, qu]
                wy = arm_i * gathered[c, 9, qu] + arm_j * gathered[c, 12, qu]
                wz = arm_i * gathered[c, 10, qu] + arm_j * gathered[c, 13, qu]
                vx = gathered[c, 5, qu] - (wy * nz - wz * ny)
                vy = gathered[c, 6, qu] - (wz * nx - wx * nz)
                vz = gathered[c, 7, qu] - (wx * ny - wy * nx)
                (fx, fy, fz, tx, ty, tz, sx, sy, sz, fl) = dry_contact_force(
                    nx, ny, nz, overlap, vx, vy, vz, ri * rj * dist * w, prm, dt,
                    spring[0, k], spring[1, k], spring[2, k], flags[k], damping_cap(prm, ri * ri * ri, rj * rj * rj))
                spring[0, k] = sx
                spring[1, k] = sy
                spring[2, k] = sz
                flags[k] = fl
                scratch[c, 0, qu] = fx
                scratch[c, 1, qu] = fy
                scratch[c, 2, qu] = fz
                scratch[c, 3, qu] = ny * tz - nz * ty
                scratch[c, 4, qu] = nz * tx - nx * tz
                scratch[c, 5, qu] = nx * ty - ny * tx
                scratch[c, 6, qu] = arm_i
                scratch[c, 7, qu] = arm_j
                scratch[c, 8, qu] = overlap
                if overlap > overlap_limit * min(ri, rj):
                    deep = 1
            if deep:  # rare: some pair of the block overlaps by more than overlap_limit
                for k in range(k0, row_start[r_end]):
                    ratio = scratch[c, 8, k - k0] / min(kin[owner[k], 3], kin[neighbours[k], 3])
                    if ratio > worst:
                        worst = ratio
            _scatter_block(c, r, r_end, k0, row_start, neighbours, scratch, buf)
            r = r_end
        worst_overlap[c] = worst if worst > overlap_limit else 0.0


@njit(cache=True, parallel=True, fastmath=FAST, error_model="numpy")
def _cohesive_blocks(kin, row_start, neighbours, owner, spring, flags, radius_jkr, bounds, buf, scratch, gathered,
                     prm, reach_extra, dt, px, py, pz, lx, ly, lz, overlap_limit, worst_overlap):
    """The cohesive pair forces (no rolling resistance) over blocks of whole rows, as the
    non-cohesive loop of ``pair_forces``: the law runs over a block's pairs in a loop that LLVM
    vectorises, with the JKR radius by two Newton steps (``laws._jkr_radius_two_steps``); the pairs
    where those do not converge (new necks, the fold) are evaluated again by the scalar law
    (``_cohesive_pair``) before the results go to the rows and partners. The vectorised loop uses
    the scalar loop's arithmetic, so the forces and the history are those of ``_pair_rows``.
    Why: in a run the scalar loop is bound by the latency of each pair's chain (docs/engine.md,
    "In the loop"); over a block the pairs' chains run side by side."""
    for c in prange(bounds.shape[0] - 1):
        worst = 0.0
        r = bounds[c]
        row_hi = bounds[c + 1]
        while r < row_hi:
            k0 = row_start[r]
            r_end = _block_end(r, row_hi, row_start)
            base = np.uint64(k0)
            deep = 0
            again = 0
            count = row_start[r_end] - k0
            _gather_block(c, k0, count, owner, neighbours, kin, lx, ly, lz, px, py, pz, gathered)
            for q in range(count):
                k = base + np.uint64(q)
                qu = np.uint64(q)
                ri = gathered[c, 3, qu]
                dx = gathered[c, 0, qu]
                dy = gathered[c, 1, qu]
                dz = gathered[c, 2, qu]
                rj = gathered[c, 4, qu]
                r_sum = ri + rj
                dist = math.sqrt(dx * dx + dy * dy + dz * dz)
                w = 1.0 / (dist * r_sum)
                inv = r_sum * w
                nx = dx * inv
                ny = dy * inv
                nz = dz * inv
                overlap = r_sum - dist
                arm_i = ri - 0.5 * overlap
                arm_j = rj - 0.5 * overlap
                wx = arm_i * gathered[c, 8, qu] + arm_j * gathered[c, 11, qu]
                wy = arm_i * gathered[c, 9, qu] + arm_j * gathered[c, 12, qu]
                wz = arm_i * gathered[c, 10, qu] + arm_j * gathered[c, 13, qu]
                vx = gathered[c, 5, qu] - (wy * nz - wz * ny)
                vy = gathered[c, 6, qu] - (wz * nx - wx * nz)
                vz = gathered[c, 7, qu] - (wx * ny - wy * nx)
                s0 = spring[0, k]
                s1 = spring[1, k]
                s2 = spring[2, k]
                f0 = flags[k]
                a0 = radius_jkr[k]
                (fx, fy, fz, tx, ty, tz, sx, sy, sz, fl, a) = cohesive_contact_force(
                    nx, ny, nz, overlap, vx, vy, vz, ri * rj * dist * w, prm, dt, s0, s1, s2, f0, a0,
                    damping_cap(prm, ri * ri * ri, rj * rj * rj))
                # a pair evaluated again below keeps its history for that
                spring[0, k] = sx if a >= 0.0 else s0
                spring[1, k] = sy if a >= 0.0 else s1
                spring[2, k] = sz if a >= 0.0 else s2
                flags[k] = fl if a >= 0.0 else f0
                radius_jkr[k] = a if a >= 0.0 else a0
                scratch[c, 0, qu] = fx
                scratch[c, 1, qu] = fy
                scratch[c, 2, qu] = fz
                scratch[c, 3, qu] = ny * tz - nz * ty
                scratch[c, 4, qu] = nz * tx - nx * tz
                scratch[c, 5, qu] = nx * ty - ny * tx
                scratch[c, 6, qu] = arm_i
                scratch[c, 7, qu] = arm_j
                scratch[c, 8, qu] = overlap
                scratch[c, 9, qu] = 1.0 if a < 0.0 else 0.0
                if a < 0.0:
                    again = 1
                if overlap > overlap_limit * min(ri, rj):
                    deep = 1
            if again:  # new necks and slow convergence: the scalar law, from the kept history
                for k in range(k0, row_start[r_end]):
                    q = k - k0
                    if scratch[c, 9, q] != 0.0:
                        _cohesive_pair(k, owner[k], neighbours[k], kin, spring, flags, radius_jkr, prm, reach_extra,
                                       dt, px, py, pz, lx, ly, lz, scratch, c, q)
            if deep:  # rare: the guard measures the overlap beyond the pair's adhesive equilibrium
                for k in range(k0, row_start[r_end]):
                    ri = kin[owner[k], 3]
                    rj = kin[neighbours[k], 3]
                    r_min = ri if ri < rj else rj
                    overlap = scratch[c, 8, k - k0]
                    if overlap > overlap_limit * r_min:
                        excess = overlap_beyond_equilibrium(overlap, ri * rj / (ri + rj), prm)
                        if excess / r_min > worst:
                            worst = excess / r_min
            _scatter_block(c, r, r_end, k0, row_start, neighbours, scratch, buf)
            r = r_end
        worst_overlap[c] = worst


@njit(cache=True, fastmath=FAST, inline="always")
def _pair_rows(row_lo, row_hi, kin, row_start, neighbours, spring, flags, radius_jkr, fb, prm, cohesive,
               reach_extra, dt, px, py, pz, lx, ly, lz, overlap_limit, resist=False):
    """Contact forces of the list rows row_lo <= i < row_hi into the force buffer ``fb``
    (N, 6); returns the largest xi / min(R_i, R_j) above ``overlap_limit`` (0 if none).
    ``px, py, pz``: 1 on periodic axes; ``lx, ly, lz`` box lengths (m). ``resist`` (a constant
    where called, as ``cohesive``): rolling / twisting resistance, ``spring`` then has
    RESISTANCE_SPRING_ROWS rows (rows 3-6 their history)."""
    worst = 0.0
    for i in range(row_lo, row_hi):
        xi_ = kin[i, 0]
        yi_ = kin[i, 1]
        zi_ = kin[i, 2]
        ri = kin[i, 3]
        vix = kin[i, 4]
        viy = kin[i, 5]
        viz = kin[i, 6]
        wix = kin[i, 7]
        wiy = kin[i, 8]
        wiz = kin[i, 9]
        ri3 = ri * ri * ri
        fix = 0.0
        fiy = 0.0
        fiz = 0.0
        tix = 0.0
        tiy = 0.0
        tiz = 0.0
        for p in range(row_start[i], row_start[i + 1]):
            j = neighbours[p]
            dx = minimum_image(xi_ - kin[j, 0], lx, px)
            dy = minimum_image(yi_ - kin[j, 1], ly, py)
            dz = minimum_image(zi_ - kin[j, 2], lz, pz)
            rj = kin[j, 3]
            r_sum = ri + rj
            reach = r_sum + reach_extra
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= reach * reach:
                if flags[p] != 0:
                    flags[p] = 0
                    for d in range(spring.shape[0]):
                        spring[d, p] = 0.0
                    radius_jkr[p] = 0.0
                continue
            dist = math.sqrt(d2)
            w = 1.0 / (dist * r_sum)  # 1 / |d| and R* with one division, as the vectorised loops
            inv = r_sum * w
            nx = dx * inv
            ny = dy * inv
            nz = dz * inv
            overlap = r_sum - dist
            arm_i = ri - 0.5 * overlap
            arm_j = rj - 0.5 * overlap
            # relative velocity at the contact point: v_i - v_j - (arm_i w_i + arm_j w_j) x n
            wx = arm_i * wix + arm_j * kin[j, 7]
            wy = arm_i * wiy + arm_j * kin[j, 8]
            wz = arm_i * wiz + arm_j * kin[j, 9]
            vx = vix - kin[j, 4] - (wy * nz - wz * ny)
            vy = viy - kin[j, 5] - (wz * nx - wx * nz)
            vz = viz - kin[j, 6] - (wx * ny - wy * nx)
            r_eff = ri * rj * dist * w
            cap = damping_cap(prm, ri3, rj * rj * rj)
            (fx, fy, fz, tx, ty, tz, sx, sy, sz, fl, a) = contact_force(
                nx, ny, nz, overlap, vx, vy, vz, r_eff, cohesive, prm, dt,
                spring[0, p], spring[1, p], spring[2, p], flags[p], radius_jkr[p], cap)
            if resist:
                mx, my, mz, r0, r1, r2, phi = resistance_torque(
                    nx, ny, nz, overlap, vx, vy, vz, wix - kin[j, 7], wiy - kin[j, 8], wiz - kin[j, 9], r_eff, prm,
                    dt, spring[3, p], spring[4, p], spring[5, p], spring[6, p], cap)
                spring[3, p] = r0
                spring[4, p] = r1
                spring[5, p] = r2
                spring[6, p] = phi
                tix += mx
                tiy += my
                tiz += mz
                fb[j, 3] -= mx
                fb[j, 4] -= my
                fb[j, 5] -= mz
            spring[0, p] = sx
            spring[1, p] = sy
            spring[2, p] = sz
            if fl != flags[p]:
                flags[p] = fl
            if cohesive:
                radius_jkr[p] = a
            fix += fx
            fiy += fy
            fiz += fz
            fb[j, 0] -= fx
            fb[j, 1] -= fy
            fb[j, 2] -= fz
            # torque on i: (-arm_i n) x F_t; on j: (arm_j n) x (-F_t)
            cx = ny * tz - nz * ty
            cy = nz * tx - nx * tz
            cz = nx * ty - ny * tx
            tix -= arm_i * cx
            tiy -= arm_i * cy
            tiz -= arm_i * cz
            fb[j, 3] -= arm_j * cx
            fb[j, 4] -= arm_j * cy
            fb[j, 5] -= arm_j * cz
            r_min = ri if ri < rj else rj
            if overlap > overlap_limit * r_min:
                # a cohesive contact rests at its adhesive equilibrium overlap (2-2.6 % of the
                # radius for the smallest particles): the guard measures what lies beyond it
                # (R* by its own division, as the vectorised cohesive loop's guard)
                excess = overlap_beyond_equilibrium(overlap, ri * rj / r_sum, prm) if cohesive else overlap
                if excess / r_min > worst:
                    worst = excess / r_min
        fb[i, 0] += fix
        fb[i, 1] += fiy
        fb[i, 2] += fiz
        fb[i, 3] += tix
        fb[i, 4] += tiy
        fb[i, 5] += tiz
    return worst


@njit(cache=True, fastmath=FAST, inline="always")
def wall_forces_on(i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags, wall_radius_jkr, prm,
                   cohesive_material, reach_extra, dt, resist):
    """Force and torque of all walls on particle i, updating its wall history (a 7-tuple, below).

    ``cohesive_material`` (a compile-time constant where called) gates ``wall_cohesive``;
    ``resist``: rolling / twisting resistance (a constant in the cohesive copies).
    Returns (fx, fy, fz, tx, ty, tz, worst) with worst = largest xi / R_i above the guard's
    limit (beyond the adhesive equilibrium for a cohesive wall), 0 if none.
    """
    fx = 0.0
    fy = 0.0
    fz = 0.0
    qx = 0.0
    qy = 0.0
    qz = 0.0
    worst = 0.0
    r = kin[i, 3]
    # Called only for the particles ``near_a_wall`` (``integrator.finish_step``).
    for w in range(wall_kind.shape[0]):
        overlap, nx, ny, nz = wall_contact(wall_kind[w], wall_geometry[w], kin[i, 0], kin[i, 1], kin[i, 2], r)
        cohesive = cohesive_material and wall_cohesive[w]
        reach = reach_extra if cohesive else 0.0
        if overlap <= -reach:
            if wall_flags[i, w] != 0:
                wall_flags[i, w] = 0
                for d in range(wall_spring.shape[2]):
                    wall_spring[i, w, d] = 0.0
                wall_radius_jkr[i, w] = 0.0
            continue
        # the wall's lever arm is the radius, so Iw + R n x m v is conserved at a plane
        wx = r * kin[i, 7]
        wy = r * kin[i, 8]
        wz = r * kin[i, 9]
        vwall = wall_velocity[w] if wall_kind[w] == KIND_BLADE else 0.0
        vx = kin[i, 4] - vwall - (wy * nz - wz * ny)
        vy = kin[i, 5] - (wz * nx - wx * nz)
        vz = kin[i, 6] - (wx * ny - wy * nx)
        # R* of the wall contact is R_i; r_w is R_i to the bit (overlap is finite) but varies with
        # the wall, so LLVM cannot hoist the JKR law's cube roots (a new neck's start, the fold,
        # the guard's equilibrium), all functions of R_i alone, out of this loop, where they ran
        # for every particle near a wall: the cohesive wall pass took 1.8x as long
        # (docs/engine.md, "The wall pass without hoisted cube roots")
        r_w = r + 0.0 * overlap
        (gx, gy, gz, tx, ty, tz, sx, sy, sz, fl, a) = contact_force(
            nx, ny, nz, overlap, vx, vy, vz, r_w, cohesive, prm, dt,
            wall_spring[i, w, 0], wall_spring[i, w, 1], wall_spring[i, w, 2], wall_flags[i, w],
            wall_radius_jkr[i, w], wall_damping_cap(prm, r * r * r))
        wall_spring[i, w, 0] = sx
        wall_spring[i, w, 1] = sy
        wall_spring[i, w, 2] = sz
        wall_flags[i, w] = fl
        wall_radius_jkr[i, w] = a
        fx += gx
        fy += gy
        fz += gz
        qx -= r * (ny * tz - nz * ty)
        qy -= r * (nz * tx - nx * tz)
        qz -= r * (nx * ty - ny * tx)
        if resist:
            # walls do not turn: w_i - w_wall = w_i
            mx, my, mz, r0, r1, r2, phi = resistance_torque(
                nx, ny, nz, overlap, vx, vy, vz, kin[i, 7], kin[i, 8], kin[i, 9], r, prm, dt,
                wall_spring[i, w, 3], wall_spring[i, w, 4], wall_spring[i, w, 5], wall_spring[i, w, 6],
                wall_damping_cap(prm, r * r * r))
            wall_spring[i, w, 3] = r0
            wall_spring[i, w, 4] = r1
            wall_spring[i, w, 5] = r2
            wall_spring[i, w, 6] = phi
            qx += mx
            qy += my
            qz += mz
        if overlap > prm[P_OVERLAP_LIMIT] * r:  # rare: the cube root of the equilibrium only then
            excess = overlap_beyond_equilibrium(overlap, r_w, prm) if cohesive else overlap
            if excess / r > worst:
                worst = excess / r
    return fx, fy, fz, qx, qy, qz, worst


@njit(cache=True, inline="always")
def buffered_force(i, buf, spans):
    """Pair contact force (N) and torque (N m) on particle i: the sum of its chunk-buffer entries,
    which are cleared for the next ``pair_forces``. Returns (fx, fy, fz, tx, ty, tz)."""
    fx = 0.0
    fy = 0.0
    fz = 0.0
    qx = 0.0
    qy = 0.0
    qz = 0.0
    for b in range(spans.shape[0]):
        if spans[b, 0] <= i < spans[b, 1] or spans[b, 2] <= i < spans[b, 3]:
            fx += buf[b, i, 0]
            fy += buf[b, i, 1]
            fz += buf[b, i, 2]
            qx += buf[b, i, 3]
            qy += buf[b, i, 4]
            qz += buf[b, i, 5]
            for d in range(6):
                buf[b, i, d] = 0.0
    return fx, fy, fz, qx, qy, qz


@njit(cache=True, inline="always")
def near_a_wall(i, kin, wall_kind, wall_geometry, wall_flags, reach):
    """True when particle i is within ``reach`` (m; the largest wall interaction range, 0 without
    cohesion) of some wall or has history there: the particles for which ``wall_forces_on`` does
    anything. For all others it returns zeros (+0.0) and changes no history, so they can skip it."""
    for w in range(wall_kind.shape[0]):
        if wall_flags[i, w] != 0:
            return True
        if may_touch(wall_kind[w], wall_geometry[w], kin[i, 0], kin[i, 2], kin[i, 3], reach):
            return True
    return False


#: relative margin of ``list_wall_candidates``'s widened reach, for the rounding of the bound below
CANDIDATE_MARGIN = 1e-6


@njit(cache=True, parallel=True)
def list_wall_candidates(kin, reference, part_bounds, wall_kind, wall_geometry, wall_flags, reach, half_skin,
                         blade_travel, periodic, candidates, counts):
    """The particles that can come ``near_a_wall`` before a blade moves by more than ``blade_travel`` (m).

    Writes chunk c's candidates, in increasing order, to ``candidates[part_bounds[c]:]`` and their number to
    ``counts[c]``. A candidate has history at a wall now, or its reference position (the list build's, within
    ``half_skin`` of every position the steps until the next rebuild evaluate) lies within ``reach`` (m; 0
    without cohesion) + ``half_skin`` (+ ``blade_travel`` for a blade) of a wall as it stands now. Walls are
    convex and distance is 1-Lipschitz, so every particle ``near_a_wall`` at those steps is a candidate, and
    only the candidates need the test; a particle's history at a wall starts only where it is near, so the
    others keep none. Every particle is a candidate with an infinite ``blade_travel`` or a box periodic in x
    or z (where the reference may be a box length from the position).
    """
    n_chunks = part_bounds.shape[0] - 1
    every = not math.isfinite(blade_travel) or periodic[0] or periodic[2]
    plane_reach = (reach + half_skin) * (1.0 + CANDIDATE_MARGIN)
    blade_reach = (reach + half_skin + blade_travel) * (1.0 + CANDIDATE_MARGIN)
    for c in prange(n_chunks):
        lo = part_bounds[c]
        hi = part_bounds[c + 1]
        k = lo
        for i in range(lo, hi):
            take = every
            if not take:
                for w in range(wall_kind.shape[0]):
                    widened = blade_reach if wall_kind[w] == KIND_BLADE else plane_reach
                    if wall_flags[i, w] != 0 or may_touch(wall_kind[w], wall_geometry[w], reference[i, 0],
                                                          reference[i, 2], kin[i, 3], widened):
                        take = True
                        break
            if take:
                candidates[k] = i
                k += 1
        counts[c] = k - lo


@njit(cache=True)
def blade_step(wall_kind, wall_velocity, dt):
    """The largest distance (m) a blade moves in one step of ``dt`` (s); 0 without a blade."""
    largest = 0.0
    for w in range(wall_kind.shape[0]):
        if wall_kind[w] == KIND_BLADE:
            largest = max(largest, abs(wall_velocity[w] * dt))
    return largest


def every_particle_a_candidate(part_bounds):
    """``(candidates, counts)`` for ``finish_step`` naming every particle (each chunk its own range)."""
    bounds = np.asarray(part_bounds, dtype=np.int64)
    return np.arange(bounds[-1], dtype=np.int64), np.diff(bounds)
