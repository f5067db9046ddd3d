"""Neighbour search: cell list, spatial sorting and a half Verlet list with a skin.

Particles are sorted by cell at every rebuild so that neighbours are close in memory.
The list holds each pair once (j > i in the sorted order) when the centre distance is
below R_i + R_j + interaction range + skin; it stays valid until some particle has
moved more than half the skin since the rebuild.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: the cell array may hold at most this many cells per particle (plus a constant)
MAX_CELLS_PER_PARTICLE = 8


def cell_grid(positions: np.ndarray, box_lo: np.ndarray, box_hi: np.ndarray, periodic: np.ndarray,
              cell_min: float):
    """Cell grid covering the particles: (origin (3,), cell length (3,), cells per axis (3,)).

    Periodic axes are divided exactly (at least 3 cells, else a single cell and the
    minimum image); open axes span the particles' extent, cells at least ``cell_min`` (m).
    """
    origin = np.zeros(3)
    extent = np.zeros(3)
    length = np.zeros(3)
    count = np.ones(3, dtype=np.int64)
    n = positions.shape[0]
    for d in range(3):
        if periodic[d]:
            extent[d] = box_hi[d] - box_lo[d]
            origin[d] = box_lo[d]
        elif n:
            origin[d] = positions[:, d].min()
            extent[d] = positions[:, d].max() - origin[d]
        c = max(int(math.floor(extent[d] / cell_min)), 1)
        if periodic[d] and c < 3:
            c = 1
        count[d] = c
    limit = MAX_CELLS_PER_PARTICLE * n + 64
    while count.prod() > limit and any(not periodic[d] and count[d] > 1 for d in range(3)):
        for d in range(3):
            if not periodic[d]:
                count[d] = max(1, count[d] // 2)
    for d in range(3):
        length[d] = extent[d] / count[d] if periodic[d] else max(extent[d] / count[d], cell_min)
    return origin, length, count


@njit(cache=True, parallel=True)
def cell_keys(positions, origin, length, count):
    """Linear cell index of each particle (int64), clamped to the grid.

    x varies slowest and z fastest: columns of cells, slabs along x. Thread chunks are then
    slabs in x (the spreading direction), and pairs across the periodic y boundary stay
    close in memory.
    """
    n = positions.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in prange(n):
        c = np.empty(3, dtype=np.int64)
        for d in range(3):
            k = int(math.floor((positions[i, d] - origin[d]) / length[d]))
            if k < 0:
                k = 0
            elif k >= count[d]:
                k = count[d] - 1
            c[d] = k
        keys[i] = (c[0] * count[1] + c[1]) * count[2] + c[2]
    return keys


@njit(cache=True)
def cell_starts(sorted_keys, n_cells):
    """CSR offsets (n_cells + 1) of the particles of each cell in key-sorted order."""
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for k in sorted_keys:
        start[k + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    return start


@njit(cache=True, inline="always")
def minimum_image(dx, length, periodic):
    """Component ``dx`` (m) of a separation mapped to the nearest periodic image."""
    if periodic:
        half = 0.5 * length
        if dx > half:
            dx -= length
        elif dx < -half:
            dx += length
    return dx


#: rows of the half list written in the single scan; longer rows are scanned a second time
ROW_CAPACITY = 16


@njit(cache=True, inline="always")
def _cell_span(x, reach, origin, length, n_cells, periodic):
    """Cell indices [lo, hi] along one axis within ``reach`` (m) of ``x`` (m), each cell once:
    unwrapped on a periodic axis (a span covering the whole axis is cut to one period),
    clamped to the grid on an open axis (the grid covers the particles there)."""
    lo = int(math.floor((x - reach - origin) / length))
    hi = int(math.floor((x + reach - origin) / length))
    if periodic:
        if hi - lo + 1 > n_cells:
            return 0, n_cells - 1
        return lo, hi
    return max(lo, 0), min(hi, n_cells - 1)


@njit(cache=True, inline="always")
def _wrapped(u, n_cells):
    """Unwrapped cell index ``u`` (at most one period outside the grid) mapped into [0, n_cells)."""
    if u < 0:
        return u + n_cells
    return u - n_cells if u >= n_cells else u


@njit(cache=True)
def _scan_neighbours(i, positions, radii, start, origin, length, count, periodic, box_len, extra, r_max,
                     out, capacity):
    """Half-list neighbours j > i of particle i, written to ``out`` while fewer than ``capacity``;
    returns their number.

    The cells scanned are those within r_i + r_max + extra of particle i (``_cell_span``), and
    a cell is skipped when its box lies farther than that or all its particles precede i.
    """
    xi = positions[i, 0]
    yi = positions[i, 1]
    zi = positions[i, 2]
    ri = radii[i]
    reach_i = ri + r_max + extra
    reach2 = reach_i * reach_i
    x_lo, x_hi = _cell_span(xi, reach_i, origin[0], length[0], count[0], periodic[0])
    y_lo, y_hi = _cell_span(yi, reach_i, origin[1], length[1], count[1], periodic[1])
    z_lo, z_hi = _cell_span(zi, reach_i, origin[2], length[2], count[2], periodic[2])
    found = 0
    nyz = count[1] * count[2]
    for ux in range(x_lo, x_hi + 1):
        x = _wrapped(ux, count[0])
        # particles are sorted by cell, x slowest: a slab (column) whose particles all precede
        # i holds no j > i
        if start[(x + 1) * nyz] <= i + 1:
            continue
        # distance from particle i to the cell's slab (minimum image on a periodic axis)
        gx = minimum_image(xi - (origin[0] + (ux + 0.5) * length[0]), box_len[0], periodic[0])
        gx = max(abs(gx) - 0.5 * length[0], 0.0)
        gx2 = gx * gx
        if gx2 >= reach2:
            continue
        for uy in range(y_lo, y_hi + 1):
            y = _wrapped(uy, count[1])
            column = (x * count[1] + y) * count[2]
            if start[column + count[2]] <= i + 1:
                continue
            gy = minimum_image(yi - (origin[1] + (uy + 0.5) * length[1]), box_len[1], periodic[1])
            gy = max(abs(gy) - 0.5 * length[1], 0.0)
            gxy2 = gx2 + gy * gy
            if gxy2 >= reach2:
                continue
            for uz in range(z_lo, z_hi + 1):
                z = _wrapped(uz, count[2])
                c = column + z
                j_lo = max(start[c], i + 1)
                if j_lo >= start[c + 1]:
                    continue
                gz = minimum_image(zi - (origin[2] + (uz + 0.5) * length[2]), box_len[2], periodic[2])
                gz = max(abs(gz) - 0.5 * length[2], 0.0)
                if gxy2 + gz * gz >= reach2:
                    continue
                for j in range(j_lo, start[c + 1]):
                    dx = minimum_image(xi - positions[j, 0], box_len[0], periodic[0])
                    dy = minimum_image(yi - positions[j, 1], box_len[1], periodic[1])
                    dz = minimum_image(zi - positions[j, 2], box_len[2], periodic[2])
                    reach = ri + radii[j] + extra
                    if dx * dx + dy * dy + dz * dz < reach * reach:
                        if found < capacity:
                            out[found] = j
                        found += 1
    return found


@njit(cache=True, parallel=True)
def build_half_list(positions, radii, start, origin, length, count, periodic, box_len, extra):
    """Half Verlet list in CSR form: (row_start (N+1,), neighbours (P,) int32), each row in
    ascending order of j.

    Particles must be sorted by their ``cell_keys`` on the grid ``origin``, ``length``,
    ``count`` (any cell length works), ``start`` the grid's ``cell_starts``; ``extra`` = interaction range + skin (m). One scan
    writes the rows of up to ROW_CAPACITY entries; longer rows are scanned again.
    """
    n = positions.shape[0]
    r_max = radii.max() if n else 0.0
    counts = np.zeros(n + 1, dtype=np.int64)
    rows = np.empty((n, ROW_CAPACITY), dtype=np.int32)
    for i in prange(n):
        counts[i + 1] = _scan_neighbours(i, positions, radii, start, origin, length, count, periodic, box_len,
                                         extra, r_max, rows[i], ROW_CAPACITY)
    row_start = np.cumsum(counts)
    neighbours = np.empty(row_start[n], dtype=np.int32)
    for i in prange(n):
        lo = row_start[i]
        m = row_start[i + 1] - lo
        if m > ROW_CAPACITY:
            _scan_neighbours(i, positions, radii, start, origin, length, count, periodic, box_len, extra, r_max,
                             neighbours[lo:lo + m], m)
        else:
            for q in range(m):
                neighbours[lo + q] = rows[i, q]
        # ascending j (insertion sort; rows are short): the order is then a function of the
        # particle order alone, not of the cell size
        for q in range(lo + 1, lo + m):
            v = neighbours[q]
            w = q
            while w > lo and neighbours[w - 1] > v:
                neighbours[w] = neighbours[w - 1]
                w -= 1
            neighbours[w] = v
    return row_start, neighbours


@njit(cache=True)
def split_rows(row_start, neighbours, n_chunks):
    """Chunks of rows with balanced pair counts for the per-thread pair kernel.

    Returns (bounds (n_chunks+1,), spans (n_chunks, 4)): chunk t owns rows
    bounds[t] <= i < bounds[t+1] and writes forces only to particles in
    [spans[t,0], spans[t,1]) and [spans[t,2], spans[t,3]). The second interval holds
    the far partners of pairs across a periodic boundary, so that a chunk's buffer is
    not cleared and summed over the whole system.
    """
    n = row_start.shape[0] - 1
    bounds = np.zeros(n_chunks + 1, dtype=np.int64)
    total = row_start[n] + n  # one unit of work per row besides its pairs
    t = 1
    for i in range(n):
        while t < n_chunks and row_start[i] + i >= t * total / n_chunks:
            bounds[t] = i
            t += 1
    while t <= n_chunks:
        bounds[t] = n
        t += 1
    bounds[n_chunks] = n
    spans = np.zeros((n_chunks, 4), dtype=np.int64)
    for c in range(n_chunks):
        lo, hi = bounds[c], bounds[c + 1]
        outside = neighbours[row_start[lo]:row_start[hi]]
        outside = np.unique(outside[outside >= hi])
        spans[c, 0] = lo
        spans[c, 1] = hi
        spans[c, 2] = hi
        spans[c, 3] = hi
        if outside.size == 0:
            continue
        # split at the widest gap in the touched indices beyond the chunk's own rows
        edges = np.empty(outside.size + 1, dtype=np.int64)
        edges[0] = hi - 1
        edges[1:] = outside
        gaps = edges[1:] - edges[:-1]
        g = np.argmax(gaps)
        if gaps[g] > max(64, n // 16):
            spans[c, 1] = edges[g] + 1
            spans[c, 2] = edges[g + 1]
            spans[c, 3] = outside[-1] + 1
        else:
            spans[c, 1] = outside[-1] + 1
            spans[c, 2] = spans[c, 1]
            spans[c, 3] = spans[c, 1]
    return bounds, spans


@njit(cache=True, inline="always")
def spheres_overlap(positions, radii, i, j, periodic, box_len):
    """True when spheres i and j overlap (xi > 0), minimum image on periodic axes."""
    dx = minimum_image(positions[i, 0] - positions[j, 0], box_len[0], periodic[0])
    dy = minimum_image(positions[i, 1] - positions[j, 1], box_len[1], periodic[1])
    dz = minimum_image(positions[i, 2] - positions[j, 2], box_len[2], periodic[2])
    r = radii[i] + radii[j]
    return dx * dx + dy * dy + dz * dz < r * r


@njit(cache=True)
def count_contacts(positions, radii, row_start, neighbours, periodic, box_len):
    """Number of listed pairs that overlap (xi > 0)."""
    total = 0
    for i in range(row_start.shape[0] - 1):
        for p in range(row_start[i], row_start[i + 1]):
            if spheres_overlap(positions, radii, i, neighbours[p], periodic, box_len):
                total += 1
    return total
