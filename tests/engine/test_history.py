"""Per-pair contact history bookkeeping of the Verlet list (engine/history.py)."""

import numpy as np

from powderbed.engine.history import contacts_first


def test_contacts_first_is_a_stable_partition_of_each_row():
    """Entries with history or overlapping now move to the front of their row, in order."""
    rng = np.random.default_rng(3)
    n = 500
    counts = rng.integers(0, 7, n)
    row_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    p_total = int(row_start[-1])
    positions = rng.random((n, 3)) * 1e-4
    radii = np.full(n, 1.5e-5)
    neighbours = rng.integers(0, n, p_total).astype(np.int32)
    spring = rng.normal(size=(3, p_total))
    flags = ((rng.random(p_total) < 0.3) * rng.integers(1, 4, p_total)).astype(np.uint8)
    radius_jkr = rng.random(p_total)
    owner = np.repeat(np.arange(n), counts)
    overlapping = np.linalg.norm(positions[owner] - positions[neighbours], axis=1) < 2 * radii[0]
    first = (flags != 0) | overlapping
    assert 0 < np.sum(overlapping & (flags == 0)) and 0 < np.sum(~first)  # all three kinds occur
    order = []
    for i in range(n):
        row = range(row_start[i], row_start[i + 1])
        order += [p for p in row if first[p]] + [p for p in row if not first[p]]
    order = np.array(order, dtype=np.int64)
    expected = [neighbours[order], spring[:, order], flags[order], radius_jkr[order]]
    contacts_first(row_start, neighbours, spring, flags, radius_jkr, positions, radii,
                   np.zeros(3, dtype=np.bool_), np.ones(3))
    for got, want in zip((neighbours, spring, flags, radius_jkr), expected):
        np.testing.assert_array_equal(got, want)
