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
from powderbed.engine.forces import PAIR_BLOCK, SCRATCH_FIELDS, _pair_rows, pair_forces, scratch_width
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
    worst_v = np.zeros(chunks)
    pair_forces(kin, row_start, neighbours, owner, spring_v, flags_v, np.zeros(p_total), bounds, buf, scratch, prm,
                False, 0.0, dt, periodic, BOX, 0.05, worst_v)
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
                np.zeros(p_total), bounds, buf, np.zeros((2, SCRATCH_FIELDS, scratch_width(row_start))), prm, False,
                0.0, 2e-7, np.zeros(3, dtype=np.bool_), BOX, 0.5, np.zeros(2))
    total = buf.sum(axis=0)
    force, torque = total[:, :3], total[:, 3:]
    f_scale = np.abs(force).max()
    assert f_scale > 0
    np.testing.assert_allclose(force.sum(axis=0) / f_scale, 0.0, atol=1e-12)
    angular = np.cross(kin[:, :3], force).sum(axis=0) + torque.sum(axis=0)
    np.testing.assert_allclose(angular / (f_scale * R), 0.0, atol=1e-9)


VECTORISATION_CHECK = """
import numpy as np
import llvmlite.binding as llvm
from powderbed import Material
from powderbed.engine.forces import SCRATCH_FIELDS, pair_forces, scratch_width
from powderbed.engine.laws import law_parameters
from powderbed.engine.neighbours import split_rows

row_start = np.array([0, 2, 3, 3], dtype=np.int64)
neighbours = np.array([1, 2, 2], dtype=np.int32)
owner = np.array([0, 0, 1], dtype=np.int32)
kin = np.zeros((3, 10))
kin[:, 0] = [0.0, 29e-6, 58e-6]
kin[:, 3] = 15e-6
bounds, _ = split_rows(row_start, neighbours, 1)
pair_forces(kin, row_start, neighbours, owner, np.zeros((3, 3)), np.zeros(3, np.uint8), np.zeros(3), bounds,
            np.zeros((1, 3, 6)), np.zeros((1, SCRATCH_FIELDS, scratch_width(row_start))),
            law_parameters(Material()), False, 0.0, 1e-7, np.zeros(3, dtype=np.bool_), np.ones(3), 0.05, np.zeros(1))
asm = "".join(lib.library.get_asm_str() for lib in pair_forces.overloads.values())
print("VECTOR" if "vsqrtpd" in asm and "gather" in asm else "SCALAR")
from powderbed.engine.forces import _cohesive_blocks
pair_forces(kin, row_start, neighbours, owner, np.zeros((3, 3)), np.zeros(3, np.uint8), np.zeros(3), bounds,
            np.zeros((1, 3, 6)), np.zeros((1, SCRATCH_FIELDS, scratch_width(row_start))),
            law_parameters(Material(surface_energy=5e-4)), True, 1e-8, 1e-7, np.zeros(3, dtype=np.bool_), np.ones(3),
            0.05, np.zeros(1))
asm = "".join(lib.library.get_asm_str() for lib in _cohesive_blocks.overloads.values())
print("COHESIVE", "VECTOR" if "vsqrtpd" in asm and "gather" in asm else "SCALAR")
"""


@pytest.mark.slow
def test_the_pair_loops_are_vectorised(tmp_path):
    """A change that breaks the conditions in docs/engine.md ("Keeping the pair loop vectorised")
    leaves the results right but the loop scalar (about 1.2x slower on the Intel host it was
    measured on): compile uncached and look for packed square roots and gathers in the machine code
    (x86 with AVX2 only). The compile targets Skylake: on CPUs whose LLVM cost model has no fast
    gathers (AMD Zen 3, the development machine since 2026-12-20) LLVM keeps the loop scalar
    whatever the code, so the host's own target could not tell a broken condition from the CPU."""
    import os
    import subprocess
    import sys

    import llvmlite.binding as llvm

    features = llvm.get_host_cpu_features()
    if not features.get("avx2", False):
        pytest.skip("no AVX2 on this CPU")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path),  # inspection needs an uncached compile
           "NUMBA_CPU_NAME": "skylake"}
    done = subprocess.run([sys.executable, "-c", VECTORISATION_CHECK], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.strip().splitlines()
    assert lines[-2].endswith("VECTOR"), done.stdout[-2000:]
    assert lines[-1] == "COHESIVE VECTOR", done.stdout[-2000:]  # the cohesive block loop too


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
    worst_v = np.zeros(chunks)
    pair_forces(kin, row_start, neighbours, owner, spring_v, flags_v, radius_v, bounds, buf, scratch, prm, True,
                reach_extra, dt, periodic, BOX, 0.05, worst_v)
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
