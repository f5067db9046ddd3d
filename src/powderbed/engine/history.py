"""Per-pair contact history keyed by the particle-id pair.

The history of a pair (tangential spring displacement (m), flag bits, JKR contact
radius (m)) lives beside its Verlet-list entry; the spring is stored per component,
``spring[d, p]`` (shape (3, P)), so the vectorised pair loop reads and writes it with unit
stride. At a rebuild the active entries are
exported keyed by (smaller id, larger id), with the spring oriented from the smaller
id's side, and looked up for the new list, so history survives re-sorting, rebuilds
and removal of other particles.

With rolling or twisting resistance the spring array has RESISTANCE_SPRING_ROWS rows
(``laws``): rows 3-5 the rolling displacement and row 6 the twist angle. Both are defined
by w_i - w_j and n together, which both change sign when i and j swap, so unlike the
tangential spring they are stored as they are.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from powderbed.engine.neighbours import spheres_overlap


@njit(cache=True)
def export_active(row_start, neighbours, ids, spring, flags, radius_jkr):
    """Active entries (flags != 0) as (id_lo, id_hi, spring (K, rows), flags, a), sorted by key;
    ``spring`` is the list's (rows, P) array."""
    n = row_start.shape[0] - 1
    m = 0
    for p in range(neighbours.shape[0]):
        if flags[p] != 0:
            m += 1
    id_lo = np.empty(m, dtype=np.int64)
    id_hi = np.empty(m, dtype=np.int64)
    rows = spring.shape[0]
    s_out = np.empty((m, rows))
    f_out = np.empty(m, dtype=np.uint8)
    a_out = np.empty(m)
    k = 0
    for i in range(n):
        for p in range(row_start[i], row_start[i + 1]):
            if flags[p] == 0:
                continue
            a, b = ids[i], ids[neighbours[p]]
            sign = 1.0
            if a > b:
                a, b = b, a
                sign = -1.0
            id_lo[k] = a
            id_hi[k] = b
            for d in range(3):
                s_out[k, d] = sign * spring[d, p]
            for d in range(3, rows):
                s_out[k, d] = spring[d, p]
            f_out[k] = flags[p]
            a_out[k] = radius_jkr[p]
            k += 1
    order = np.argsort(id_lo * (id_hi.max() + 1 if m else 1) + id_hi)
    return id_lo[order], id_hi[order], s_out[order], f_out[order], a_out[order]


@njit(cache=True, inline="always")
def _copy_entry(spring, flags, radius_jkr, q, src_spring, src_flags, src_radius, k, sign):
    """Entry k of the source history (spring (rows, K)) into entry q; the tangential spring (rows
    0-2) times ``sign``, which is -1 when the other particle of the pair is now the row particle."""
    for d in range(3):
        spring[d, q] = sign * src_spring[d, k]
    for d in range(3, spring.shape[0]):
        spring[d, q] = src_spring[d, k]
    flags[q] = src_flags[k]
    radius_jkr[q] = src_radius[k]


@njit(cache=True, parallel=True)
def import_entries(row_start, neighbours, ids, id_lo, id_hi, spring_in, flags_in, radius_in):
    """History arrays (spring (rows, P), flags (P,), a (P,)) for a new list from exported
    entries (spring (K, rows))."""
    n = row_start.shape[0] - 1
    p_total = neighbours.shape[0]
    rows = spring_in.shape[1]
    spring = np.zeros((rows, p_total))
    flags = np.zeros(p_total, dtype=np.uint8)
    radius_jkr = np.zeros(p_total)
    m = id_lo.shape[0]
    if m == 0:
        return spring, flags, radius_jkr
    base = max(id_hi.max(), ids.max()) + 1
    keys = id_lo * base + id_hi
    spring_rows_first = spring_in.T  # (rows, K), as the list's own arrays
    for i in prange(n):
        for p in range(row_start[i], row_start[i + 1]):
            a, b = ids[i], ids[neighbours[p]]
            sign = 1.0
            if a > b:
                a, b = b, a
                sign = -1.0
            key = a * base + b
            k = np.searchsorted(keys, key)
            if k < m and keys[k] == key:
                _copy_entry(spring, flags, radius_jkr, p, spring_rows_first, flags_in, radius_in, k, sign)
    return spring, flags, radius_jkr


@njit(cache=True, parallel=True)
def carry_over(old_row_start, old_neighbours, old_ids, old_spring, old_flags, old_radius_jkr, row_start, neighbours,
               ids):
    """History arrays (spring (rows, P), flags (P,), a (P,)) for a new list, copied from the
    active entries of the previous list directly (the same result as ``import_entries`` of
    ``export_active``, without the sort and the searches).

    A pair is matched through the particles' ids; its tangential spring changes sign when the
    other particle becomes the row particle. Rows of the new list must be in ascending order of j
    (``neighbours.build_half_list``). Entries of particles no longer present are dropped.
    """
    p_total = neighbours.shape[0]
    rows = old_spring.shape[0]
    spring = np.zeros((rows, p_total))
    flags = np.zeros(p_total, dtype=np.uint8)
    radius_jkr = np.zeros(p_total)
    n_old = old_row_start.shape[0] - 1
    top = max(old_ids.max() if old_ids.size else 0, ids.max() if ids.size else 0)
    where = np.full(top + 1, -1, dtype=np.int64)
    for k in prange(ids.shape[0]):
        where[ids[k]] = k
    for i in prange(n_old):
        for p in range(old_row_start[i], old_row_start[i + 1]):
            if old_flags[p] == 0:
                continue
            a = where[old_ids[i]]
            b = where[old_ids[old_neighbours[p]]]
            if a < 0 or b < 0:
                continue
            sign = 1.0
            if a > b:
                a, b = b, a
                sign = -1.0
            # binary search for b in row a (ascending)
            lo = row_start[a]
            hi = row_start[a + 1]
            while lo < hi:
                mid = (lo + hi) // 2
                if neighbours[mid] < b:
                    lo = mid + 1
                else:
                    hi = mid
            if lo < row_start[a + 1] and neighbours[lo] == b:
                _copy_entry(spring, flags, radius_jkr, lo, old_spring, old_flags, old_radius_jkr, p, sign)
    return spring, flags, radius_jkr


@njit(cache=True, parallel=True)
def contacts_first(row_start, neighbours, spring, flags, radius_jkr, positions, radii, periodic, box_len):
    """Reorder each list row in place so that the pairs in contact (overlapping now, or with
    history: flags != 0) come first, keeping the order within both groups.

    The pair loop then meets its in-contact / apart branch in runs instead of at random,
    which the branch predictor handles much better (pair kernel 4-9 % faster on a settled
    bed); forces differ only by summation order. ``positions`` (m) and ``radii`` (m) in
    list order; ``periodic``, ``box_len`` (m) as for the list; ``spring`` may have any number of rows.
    """
    n = row_start.shape[0] - 1
    for i in prange(n):
        # stable in-place partition: each contact entry is rotated down to the end of the
        # first group (rows hold a few entries, so the shifts are short)
        w = row_start[i]
        for p in range(row_start[i], row_start[i + 1]):
            if flags[p] == 0 and not spheres_overlap(positions, radii, i, neighbours[p], periodic, box_len):
                continue
            if p != w:
                nb, f, a = neighbours[p], flags[p], radius_jkr[p]
                for q in range(p, w, -1):
                    neighbours[q] = neighbours[q - 1]
                    flags[q] = flags[q - 1]
                    radius_jkr[q] = radius_jkr[q - 1]
                neighbours[w], flags[w], radius_jkr[w] = nb, f, a
                for d in range(spring.shape[0]):
                    s = spring[d, p]
                    for q in range(p, w, -1):
                        spring[d, q] = spring[d, q - 1]
                    spring[d, w] = s
            w += 1
