"""The contact laws of SPEC 2.1-2.4 against their closed forms."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from powderbed import Material
from powderbed.engine.laws import (
    FLAG_NECK,
    contact_force,
    hertz_normal_force,
    jkr_contact_radius,
    jkr_neck_breaks,
    jkr_pull_off_overlap,
    jkr_zero_load_radius,
    law_parameters,
    vdw_force,
)

GAMMA = 1e-4  # J/m^2
R_EFF = 10e-6  # m
MAT = Material(surface_energy=GAMMA)
E_STAR = MAT.effective_modulus


def jkr_overlap(a):
    """JKR relation xi(a) = a^2/R* - sqrt(4 pi a gamma / E*) (SPEC 2.3)."""
    return a * a / R_EFF - math.sqrt(4 * math.pi * a * GAMMA / E_STAR)


def stable_root(xi):
    """Independent solution a(xi) >= a_c of the JKR relation by bracketing (scipy brentq)."""
    a_c = jkr_zero_load_radius(R_EFF, GAMMA, E_STAR) * 6 ** (-2 / 3)
    if jkr_overlap(a_c) >= xi:
        return a_c
    return brentq(lambda a: jkr_overlap(a) - xi, a_c, 1e-3, xtol=1e-18, rtol=1e-15)


def test_hertz_force_is_never_attractive():
    # a fast-receding contact: the viscous term exceeds the elastic one, the sum is clipped to 0
    assert hertz_normal_force(1e-8, -10.0, math.sqrt(R_EFF * 1e-8), E_STAR, 5e-6) == 0.0
    f = hertz_normal_force(1e-8, 0.0, math.sqrt(R_EFF * 1e-8), E_STAR, 5e-6)
    assert f == pytest.approx(4 / 3 * E_STAR * math.sqrt(R_EFF) * 1e-8**1.5, rel=1e-12)


def test_pull_off_overlap_matches_the_critical_point_of_the_jkr_relation():
    a0 = jkr_zero_load_radius(R_EFF, GAMMA, E_STAR)
    assert a0 == pytest.approx((9 * math.pi * GAMMA * R_EFF**2 / E_STAR) ** (1 / 3), rel=1e-14)
    a_c = a0 * 6 ** (-2 / 3)
    # a_c minimises xi(a): the displacement-controlled pull-off point
    res = minimize_scalar(jkr_overlap, bounds=(0.1 * a0, a0), method="bounded", options={"xatol": 1e-16})
    assert res.x == pytest.approx(a_c, rel=1e-5)
    assert -jkr_pull_off_overlap(R_EFF, GAMMA, E_STAR) == pytest.approx(jkr_overlap(a_c), rel=1e-12)


@pytest.mark.parametrize("warm", [False, True])
def test_jkr_contact_radius_solves_the_relation_on_the_stable_branch(warm):
    xi_t = jkr_pull_off_overlap(R_EFF, GAMMA, E_STAR)
    a_c = jkr_zero_load_radius(R_EFF, GAMMA, E_STAR) * 6 ** (-2 / 3)
    for xi in np.linspace(-xi_t, 20 * xi_t, 57):
        exact = stable_root(xi)
        guess = exact * 1.3 if warm else 0.0
        a = jkr_contact_radius(xi, R_EFF, GAMMA, E_STAR, guess)
        assert a >= a_c * (1 - 1e-12)
        tol = 1e-6 if xi > -0.999 * xi_t else 1e-3  # the root is double at the fold
        assert a == pytest.approx(exact, rel=tol)


def test_jkr_radius_from_the_previous_steps_radius_converges_in_two_newton_steps_to_round_off():
    """What the vectorised cohesive loop relies on: from a radius off by up to 1e-4 (a contact's change
    over a step or a few) the two branch-free Newton steps in s = sqrt(a) converge, give the scalar
    solver's result to the last bit, and that result is the root to round-off (quadratic convergence),
    not merely to the stopping tolerance; at the fold, or from a new neck, they hand over."""
    from powderbed.engine.laws import _jkr_radius, _jkr_radius_two_steps

    c = math.sqrt(4 * math.pi * GAMMA / E_STAR)
    xi_t = jkr_pull_off_overlap(R_EFF, GAMMA, E_STAR)
    for xi in np.linspace(-0.9 * xi_t, 20 * xi_t, 41):
        exact = stable_root(xi)
        for off in (0.0, 1e-9, -1e-6, 1e-4, -1e-4):
            a, sqrt_a, ok = _jkr_radius_two_steps(xi, R_EFF, c, exact * (1 + off))
            assert ok == 1.0, (xi / xi_t, off)
            a_s, sqrt_s = _jkr_radius(xi, R_EFF, c, exact * (1 + off))
            assert (a, sqrt_a) == (a_s, sqrt_s)
            assert a == pytest.approx(exact, rel=1e-13)
            assert sqrt_a * sqrt_a == a
    assert _jkr_radius_two_steps(xi_t, R_EFF, c, 0.0)[2] == 0.0  # a new neck: the scalar law
    assert _jkr_radius_two_steps(-xi_t, R_EFF, c, stable_root(-xi_t) * 0.9)[2] == 0.0  # below the fold
    assert _jkr_radius_two_steps(xi_t, R_EFF, c, stable_root(xi_t) * 1.1)[2] == 0.0  # too far for two steps


def test_vdw_force_follows_spec_and_vanishes_beyond_d_max():
    a_h = MAT.hamaker_constant
    d_min, d_max = MAT.vdw_min_distance, MAT.vdw_max_distance
    assert a_h == pytest.approx(24 * math.pi * d_min**2 * GAMMA)
    for gap in (0.0, 1e-9, 1e-8, 1e-7, 5e-7, d_max):
        expected = a_h * R_EFF / (6 * (gap + d_min) ** 2)
        assert vdw_force(-gap, R_EFF, a_h, d_min, d_max) == pytest.approx(expected, rel=1e-12)
    assert vdw_force(-1.0001 * d_max, R_EFF, a_h, d_min, d_max) == 0.0
    for xi in (1e-9, 1e-7):
        assert vdw_force(xi, R_EFF, a_h, d_min, d_max) == pytest.approx(a_h * R_EFF / (6 * d_min**2))


def _quasi_static_sweep(xis, prm):
    """Normal force on i along a prescribed overlap path, history carried."""
    flags, a, forces, necks = 0, 0.0, [], []
    for xi in xis:
        out = contact_force(0.0, 0.0, 1.0, xi, 0.0, 0.0, 0.0, R_EFF, True, prm, 0.0, 0.0, 0.0, 0.0, flags, a, math.inf)
        forces.append(out[2])
        flags, a = out[9], out[10]
        necks.append(bool(flags & FLAG_NECK))
    return np.array(forces), np.array(necks)


def test_jkr_hysteresis_snap_in_at_touch_and_pull_off_at_minus_xi_t():
    prm = law_parameters(MAT)
    xi_t = jkr_pull_off_overlap(R_EFF, GAMMA, E_STAR)
    a_h, d_min, d_max = MAT.hamaker_constant, MAT.vdw_min_distance, MAT.vdw_max_distance
    approach = np.linspace(-3 * xi_t, 3 * xi_t, 6001)
    retract = approach[::-1]
    f_in, neck_in = _quasi_static_sweep(approach, prm)
    f_all, neck_all = _quasi_static_sweep(np.concatenate([approach, retract]), prm)
    f_out, neck_out = f_all[approach.size:], neck_all[approach.size:]
    # approaching through the gap: van der Waals only, the neck forms when the spheres touch
    gap = approach < 0
    assert not neck_in[gap].any() and neck_in[~gap].all()
    vdw = np.array([vdw_force(x, R_EFF, a_h, d_min, d_max) for x in approach[gap]])
    np.testing.assert_allclose(-f_in[gap], vdw, rtol=1e-12)
    # retracting: the neck holds down to -xi_t and breaks below it
    holds, broken = retract > -xi_t * (1 - 1e-9), retract < -xi_t * (1 + 1e-9)  # the point -xi_t itself is round-off
    assert neck_out[holds].all() and not neck_out[broken].any()
    # under tension the force is JKR(a(xi)) + vdW, with a from the JKR relation

    def tension(xi):
        a = stable_root(xi)
        hertz = 4 / 3 * E_STAR * math.sqrt(R_EFF) * max(xi, 0) ** 1.5
        return 4 * math.sqrt(math.pi * a**3 * GAMMA * E_STAR) + vdw_force(xi, R_EFF, a_h, d_min, d_max) - hertz

    for k in range(0, retract.size, 500):
        if holds[k]:
            assert -f_out[k] == pytest.approx(tension(retract[k]), rel=1e-6)
    # maximum tensile force of the model (closed form maximised by scipy)
    best = minimize_scalar(lambda x: -tension(x), bounds=(-xi_t, 3 * xi_t), method="bounded",
                           options={"xatol": 1e-15})
    assert (-f_out).max() == pytest.approx(-best.fun, rel=1e-4)
    # at break the force drops to van der Waals alone
    k_break = np.flatnonzero(broken)[0]
    assert -f_out[k_break] == pytest.approx(vdw_force(retract[k_break], R_EFF, a_h, d_min, d_max), rel=1e-12)
    k_hold = np.flatnonzero(holds)[-1]
    assert k_break - k_hold <= 2
    assert -f_out[k_hold] == pytest.approx(tension(retract[k_hold]), rel=1e-6)


def test_neck_break_test_matches_the_pull_off_distance():
    xi_t = jkr_pull_off_overlap(R_EFF, GAMMA, E_STAR)
    assert not jkr_neck_breaks(-xi_t * (1 - 1e-9), R_EFF, GAMMA, E_STAR)
    assert jkr_neck_breaks(-xi_t * (1 + 1e-9), R_EFF, GAMMA, E_STAR)
    assert not jkr_neck_breaks(xi_t, R_EFF, GAMMA, E_STAR)
