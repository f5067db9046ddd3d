"""Neighbour search (engine/neighbours.py) and the history carried over a rebuild (engine/history.py)."""

import numpy as np
import pytest

from powderbed.engine import history, neighbours


def _brute_force_pairs(positions, radii, periodic, box_len, extra):
    d = positions[:, None, :] - positions[None, :, :]
    for a in range(3):
        if periodic[a]:
            d[..., a] -= box_len[a] * np.round(d[..., a] / box_len[a])
    dist = np.linalg.norm(d, axis=2)
    reach = radii[:, None] + radii[None, :] + extra
    i, j = np.nonzero(np.triu(dist < reach, k=1))
    return set(zip(i.tolist(), j.tolist()))


def _sorted_system(rng, n, periodic, box, cell):
    radii = rng.uniform(6e-6, 39.5e-6, n)  # the SPEC PSD's truncation bounds
    positions = rng.random((n, 3)) * box
    box_lo, box_hi = np.zeros(3), np.array(box, float)
    origin, length, count = neighbours.cell_grid(positions, box_lo, box_hi, periodic, cell)
    keys = neighbours.cell_keys(positions, origin, length, count)
    order = np.argsort(keys, kind="stable")
    positions, radii, keys = positions[order], radii[order], keys[order]
    start = neighbours.cell_starts(keys, int(count.prod()))
    return positions, radii, keys, start, origin, length, count


@pytest.mark.parametrize("fraction", [1.0, 0.5, 0.3])
@pytest.mark.parametrize("periodic", [(False, True, False), (True, True, False), (False, False, False),
                                      (False, False, True), (True, True, True)])
def test_half_list_holds_every_pair_within_reach_once_at_any_cell_size(fraction, periodic):
    """Against all pairs by brute force: polydisperse spheres (12-79 um), dense enough that
    rows exceed the single scan's capacity, periodic and open axes (z periodic too, where the cells
    in reach of a particle wrap along the fastest-varying axis of the sort), cells of the full reach
    or smaller."""
    rng = np.random.default_rng(7)
    periodic = np.array(periodic)
    box = np.array([6e-4, 3.5e-4, 3e-4])
    extra = 3e-6
    n = 1500
    cell = fraction * (2 * 39.5e-6 + extra)
    positions, radii, keys, start, origin, length, count = _sorted_system(rng, n, periodic, box, cell)
    row_start, nbr = neighbours.build_half_list(positions, radii, start, origin, length, count, periodic,
                                                box, extra)
    got = [(i, int(j)) for i in range(n) for j in nbr[row_start[i]:row_start[i + 1]]]
    assert len(got) == len(set(got))
    assert set(got) == _brute_force_pairs(positions, radii, periodic, box, extra)
    assert all(i < j for i, j in got)
    assert np.diff(row_start).max() > neighbours.ROW_CAPACITY  # the second scan was exercised
    for i in range(n):
        row = nbr[row_start[i]:row_start[i + 1]]
        assert np.all(np.diff(row) > 0)


def test_history_carried_over_equals_export_and_import_by_ids():
    """carry_over copies every active entry (spring sign flipped where the row particle changes,
    the rolling rows as they are), drops removed particles, matches import_entries(export_active)."""
    rng = np.random.default_rng(11)
    periodic = np.array([False, True, False])
    box = np.array([5e-4, 3e-4, 3e-4])
    extra = 2e-6
    cell = 0.5 * (2 * 39.5e-6 + extra)
    n = 800
    positions, radii, keys, start, origin, length, count = _sorted_system(rng, n, periodic, box, cell)
    row_start, nbr = neighbours.build_half_list(positions, radii, start, origin, length, count, periodic,
                                                box, extra)
    ids = rng.permutation(3 * n)[:n].astype(np.int64)
    p_total = nbr.size
    spring = rng.normal(size=(7, p_total))
    flags = ((rng.random(p_total) < 0.5) * rng.integers(1, 4, p_total)).astype(np.uint8)
    radius_jkr = rng.random(p_total)
    # a new order (a rebuild's sort) without a tenth of the particles
    keep = np.sort(rng.permutation(n)[: 9 * n // 10])
    new = keep[rng.permutation(keep.size)]
    pos2, radii2, ids2 = positions[new], radii[new], ids[new]
    origin2, length2, count2 = neighbours.cell_grid(pos2, np.zeros(3), box, periodic, cell)
    keys2 = neighbours.cell_keys(pos2, origin2, length2, count2)
    order = np.argsort(keys2, kind="stable")
    pos2, radii2, ids2, keys2 = pos2[order], radii2[order], ids2[order], keys2[order]
    start2 = neighbours.cell_starts(keys2, int(count2.prod()))
    row_start2, nbr2 = neighbours.build_half_list(pos2, radii2, start2, origin2, length2, count2, periodic,
                                                  box, extra)
    want = history.import_entries(row_start2, nbr2, ids2,
                                  *history.export_active(row_start, nbr, ids, spring, flags, radius_jkr))
    got = history.carry_over(row_start, nbr, ids, spring, flags, radius_jkr, row_start2, nbr2, ids2)
    assert np.count_nonzero(want[1]) > 1000
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
