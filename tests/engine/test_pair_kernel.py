"""The vectorised pair loops (non-cohesive, and cohesive) against the row-by-row scalar loop (engine/forces.py).

Both call the same contact law; they differ in how the pairs are walked (blocks of rows,
SIMD over pairs, a scalar scatter) and in the order of the sums, so forces, torques and the
updated history must agree to round-off, for any list: pairs in contact and apart, sliding
and sticking, with and without spring history, across the periodic boundary, rows longer
than a block, empty rows, and any number of chunks.
"""

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine.forces import (GATHER_FIELDS, PAIR_BLOCK, SCRATCH_FIELDS, _pair_rows, pair_forces,
                                     scratch_width)
from powderbed.engine.laws import FLAG_TOUCH, law_parameters
from powderbed.engine.neighbours import split_rows

R = 15e-6
BOX = np.array([400e-6, 300e-6, 1.0])


def _random_list(rng, n, long_row):
    """Particles in a periodic box and a half list whose pairs are close (about half in contact)."""
    pos = rng.random((n, 3)) * BOX
    pos[:, 2] = rng.random(n) * 200e-6
    radii = R * (0.7 + 0.6 * rng.random(n))
    rows = []
    for i in range(n):
        count = long_row if i == 3 else int(rng.integers(0, 7))
        rows.append(rng.choice(np.arange(i + 1, n), size=min(count, n - i - 1), replace=False) if i < n - 1
                    else np.zeros(0, dtype=np.int64))
    row_start = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
    neighbours = np.concatenate(rows).astype(np.int32)
    owner = np.repeat(np.arange(n), np.diff(row_start)).astype(np.int32)
    # put each partner at a random separation of 0.9-1.1 x (R_i + R_j) from its row particle,
    # half of them through the periodic boundary in x or y
    for p in range(neighbours.size):
        i, j = owner[p], neighbours[p]
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        pos[j] = pos[i] + direction * (radii[i] + radii[j]) * rng.uniform(0.9, 1.1)
        pos[j, :2] %= BOX[:2]
    return pos, radii, row_start, neighbours, owner


def _kinematics(rng, pos, radii):
    n = len(radii)
    kin = np.zeros((n, 10))
    kin[:, :3] = pos
    kin[:, 3] = radii
    kin[:, 4:7] = rng.normal(size=(n, 3)) * 0.05
    kin[:, 7:10] = rng.normal(size=(n, 3)) * 2e3
    return kin


@pytest.mark.parametrize("chunks", [1, 3])
def test_vectorised_pair_loop_matches_the_scalar_loop(chunks):
    rng = np.random.default_rng(11)
    n = 300
    pos, radii, row_start, neighbours, owner = _random_list(rng, n, long_row=PAIR_BLOCK + 40)
    kin = _kinematics(rng, pos, radii)
    prm = law_parameters(Material())
    p_total = neighbours.size
    spring = rng.normal(size=(3, p_total)) * 1e-8  # large and small springs: sliding and sticking pairs
    spring[:, rng.random(p_total) < 0.5] *= 1e-4
    flags = np.where(rng.random(p_total) < 0.6, FLAG_TOUCH, 0).astype(np.uint8)
    periodic = np.array([True, True, False])
    dt = 2e-7
    bounds, _ = split_rows(row_start, neighbours, chunks)
    # the vectorised kernel (non-cohesive branch of pair_forces)
    spring_v, flags_v = spring.copy(), flags.copy()
    buf = np.zeros((chunks, n, 6))
    scratch = np.zeros((chunks, SCRATCH_FIELDS, scratch_width(row_start)))
    gathered = np.zeros((chunks, GATHER_FIELDS, scratch_width(row_start)))
    worst_v = np.zeros(chunks)
    pair_forces(kin, row_start, neighbours, owner, spring_v, flags_v, np.zeros(p_total), bounds, buf, scratch,
                gathered, prm, False, 0.0, dt, periodic, BOX, 0.05, worst_v)
    # the scalar row loop over all rows at once
    spring_s, flags_s = spring.copy(), flags.copy()
    fb = np.zeros((n, 6))
    worst_s = _pair_rows(0, n, kin, row_start, neighbours, spring_s, flags_s, np.zeros(p_total), fb, prm, False,
                         0.0, dt, 1, 1, 0, BOX[0], BOX[1], BOX[2], 0.05)
    in_contact = flags_s & FLAG_TOUCH
    assert 0.1 < in_contact.mean() < 0.9  # both kinds of pair are exercised
    total = buf.sum(axis=0)
    scale = np.abs(fb).max(axis=0)
    np.testing.assert_allclose(total / scale, fb / scale, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(flags_v, flags_s)
    np.testing.assert_allclose(spring_v, spring_s, rtol=1e-12, atol=1e-12 * np.abs(spring_s).max())
    assert worst_v.max() == pytest.approx(worst_s, rel=1e-12)
    assert worst_s > 0.05  # the deep-overlap report is exercised


def test_vectorised_pair_loop_conserves_momentum_pairwise():
    """Force sum zero and angular momentum balance about the origin (non-periodic list)."""
    rng = np.random.default_rng(5)
    n = 120
    pos, radii, row_start, neighbours, owner = _random_list(rng, n, long_row=10)
    # no wrap: keep the partners where they were placed (unwrapped), as for an open box
    kin = _kinematics(rng, pos, radii)
    prm = law_parameters(Material())
    p_total = neighbours.size
    bounds, _ = split_rows(row_start, neighbours, 2)
    buf = np.zeros((2, n, 6))
    pair_forces(kin, row_start, neighbours, owner, np.zeros((3, p_total)), np.zeros(p_total, np.uint8),
                np.zeros(p_total), bounds, buf, np.zeros((2, SCRATCH_FIELDS, scratch_width(row_start))),
                np.zeros((2, GATHER_FIELDS, scratch_width(row_start))), prm, False,
                0.0, 2e-7, np.zeros(3, dtype=np.bool_), BOX, 0.5, np.zeros(2))
    total = buf.sum(axis=0)
    force, torque = total[:, :3], total[:, 3:]
    f_scale = np.abs(force).max()
    assert f_scale > 0
    np.testing.assert_allclose(force.sum(axis=0) / f_scale, 0.0, atol=1e-12)
    angular = np.cross(kin[:, :3], force).sum(axis=0) + torque.sum(axis=0)
    np.testing.assert_allclose(angular / (f_scale * R), 0.0, atol=1e-9)


VECTORISATION_CHECK = """
import numba
import numpy as np
from powderbed import Material
from powderbed.engine.forces import GATHER_FIELDS, SCRATCH_FIELDS, _cohesive_blocks, pair_forces, scratch_width
from powderbed.engine.laws import law_parameters
from powderbed.engine.neighbours import split_rows

row_start = np.array([0, 2, 3, 3], dtype=np.int64)
neighbours = np.array([1, 2, 2], dtype=np.int32)
owner = np.array([0, 0, 1], dtype=np.int32)
kin = np.zeros((3, 10))
bounds, _ = split_rows(row_start, neighbours, 1)
args = (kin, row_start, neighbours, owner, np.zeros((3, 3)), np.zeros(3, np.uint8), np.zeros(3), bounds,
        np.zeros((1, 3, 6)), np.zeros((1, SCRATCH_FIELDS, scratch_width(row_start))),
        np.zeros((1, GATHER_FIELDS, scratch_width(row_start))), law_parameters(Material(surface_energy=5e-4)),
        True, 1e-8, 1e-7, np.zeros(3, dtype=np.bool_), np.ones(3), 0.05, np.zeros(1))
# compiled, not run: the target need not be the host's
pair_forces.compile(tuple(numba.typeof(a) for a in args))
packed = {}
for name, kernel in (("all", pair_forces), ("cohesive", _cohesive_blocks)):
    asm = "".join(lib.library.get_asm_str() for lib in kernel.overloads.values())
    packed[name] = min(asm.count("vsqrtpd"), asm.count("vdivpd"))
# pair_forces' machine code holds the cohesive kernel it calls, linked in, and its own dry loop
print("DRY", "VECTOR" if packed["all"] > packed["cohesive"] else "SCALAR")
print("COHESIVE", "VECTOR" if packed["cohesive"] > 0 else "SCALAR")
"""


@pytest.mark.slow
@pytest.mark.parametrize("cpu", ["skylake", "znver3"])
def test_the_pair_loops_are_vectorised(tmp_path, cpu):
    """A change that breaks the conditions in docs/engine.md ("Keeping the pair loop vectorised")
    leaves the results right but the loops scalar (1.2-1.6x slower): compile uncached for an x86
    target and look for packed square roots and divisions in the machine code. Two targets: Intel
    Skylake, and AMD Zen 3, whose LLVM cost model has no fast gathers, so that any gather left in
    the law's loop (a gathered particle field, or a law parameter loaded inside a branch) keeps
    it scalar there. Only compiled, never run, so any x86-64 host can check both."""
    import os
    import platform
    import subprocess
    import sys

    if platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("x86-64 machine code")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path),  # inspection needs an uncached compile
           "NUMBA_CPU_NAME": cpu, "NUMBA_CPU_FEATURES": ""}  # the target's own features, not the host's
    done = subprocess.run([sys.executable, "-c", VECTORISATION_CHECK], env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.strip().splitlines()
    assert lines[-2:] == ["DRY VECTOR", "COHESIVE VECTOR"], done.stdout[-2000:]


@pytest.mark.parametrize("chunks", [1, 3])
def test_vectorised_cohesive_loop_matches_the_scalar_loop_to_the_bit(chunks):
    """The cohesive block loop (two Newton steps in SIMD, the other pairs again by the scalar law)
    against the scalar row loop: with one chunk the same numbers to the last bit (forces, torques,
    springs, flags, JKR radii, the overlap guard), with three the same up to the order of the sums.
    The list holds new necks, necks whose stored radius is converged, off by 1e-6 (two steps) or by
    10 % (more than two), pairs in the van der Waals gap, and pairs beyond reach with stale history."""
    from powderbed.engine.laws import FLAG_NECK, jkr_contact_radius, jkr_pull_off_overlap

    rng = np.random.default_rng(7)
    n = 300
    pos, radii, row_start, neighbours, owner = _random_list(rng, n, long_row=PAIR_BLOCK + 40)
    kin = _kinematics(rng, pos, radii)
    material = Material(surface_energy=5e-4)
    prm = law_parameters(material, dt=2e-7, overlap_limit=0.05)
    r_big = radii.max()
    reach_extra = max(material.vdw_max_distance,
                      jkr_pull_off_overlap(0.5 * r_big, material.surface_energy, material.effective_modulus))
    p_total = neighbours.size
    d = kin[owner, :3] - kin[neighbours, :3]
    d[:, :2] -= BOX[:2] * np.round(d[:, :2] / BOX[:2])
    xi = radii[owner] + radii[neighbours] - np.linalg.norm(d, axis=1)
    r_eff = radii[owner] * radii[neighbours] / (radii[owner] + radii[neighbours])
    spring = rng.normal(size=(3, p_total)) * 1e-8
    spring[:, rng.random(p_total) < 0.5] *= 1e-4
    touch = xi > 0
    flags = np.where(touch & (rng.random(p_total) < 0.8), FLAG_TOUCH, 0).astype(np.uint8)
    neck = (xi > -reach_extra) & (rng.random(p_total) < 0.7)
    flags[neck] |= FLAG_NECK
    flags[(xi < -2 * reach_extra) & (rng.random(p_total) < 0.5)] |= FLAG_NECK | FLAG_TOUCH  # stale, beyond reach
    radius = np.zeros(p_total)
    kind = rng.integers(0, 4, p_total)  # 0: new neck, 1: converged, 2: off by 1e-6, 3: off by 10 %
    for p in np.flatnonzero(neck & (kind > 0)):
        a = jkr_contact_radius(max(xi[p], -0.99 * jkr_pull_off_overlap(r_eff[p], 5e-4, material.effective_modulus)),
                               r_eff[p], 5e-4, material.effective_modulus, 0.0)
        radius[p] = a * (1.0, 1.0, 1.0 + 1e-6, 1.1)[kind[p]]
    dt = 2e-7
    periodic = np.array([True, True, False])
    bounds, _ = split_rows(row_start, neighbours, chunks)
    spring_v, flags_v, radius_v = spring.copy(), flags.copy(), radius.copy()
    buf = np.zeros((chunks, n, 6))
    scratch = np.zeros((chunks, SCRATCH_FIELDS, scratch_width(row_start)))
    gathered = np.zeros((chunks, GATHER_FIELDS, scratch_width(row_start)))
    worst_v = np.zeros(chunks)
    pair_forces(kin, row_start, neighbours, owner, spring_v, flags_v, radius_v, bounds, buf, scratch, gathered, prm,
                True, reach_extra, dt, periodic, BOX, 0.05, worst_v)
    spring_s, flags_s, radius_s = spring.copy(), flags.copy(), radius.copy()
    fb = np.zeros((n, 6))
    worst_s = _pair_rows(0, n, kin, row_start, neighbours, spring_s, flags_s, radius_s, fb, prm, True, reach_extra,
                         dt, 1, 1, 0, BOX[0], BOX[1], BOX[2], 0.05)
    assert 0.2 < (radius_s > 0).mean() < 0.9 and (flags_s == 0).any()  # necks, and history cleared
    np.testing.assert_array_equal(flags_v, flags_s)
    np.testing.assert_array_equal(radius_v, radius_s)
    np.testing.assert_array_equal(spring_v, spring_s)
    assert worst_s > 0.05  # the overlap guard is exercised
    if chunks == 1:
        np.testing.assert_array_equal(buf[0], fb)
        assert worst_v[0] == worst_s
    else:
        scale = np.abs(fb).max(axis=0)
        np.testing.assert_allclose(buf.sum(axis=0) / scale, fb / scale, rtol=0, atol=1e-12)
        assert worst_v.max() == worst_s
