"""Cohesion in the engine: van der Waals vs gap and the snap into a JKR contact (SPEC 2.3-2.4)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from powderbed import Material
from powderbed.engine import PlaneWall, Simulation

GAMMA = 1e-4
RADIUS = 10e-6
OPEN = dict(box_lo=(-1e-3, -1e-3, -1e-3), box_hi=(1e-3, 1e-3, 1e-3), periodic=(False, False, False),
            gravity=(0.0, 0.0, 0.0))


def force_after_one_step(sim):
    """Force on each particle from its velocity after one tiny step from rest (N)."""
    sim.step(1)
    return sim.masses[:, None] * sim.velocities / sim.dt


@pytest.mark.parametrize("gap", [0.0, 3e-9, 3e-8, 3e-7, 0.99e-6])
def test_van_der_waals_force_between_spheres_matches_spec(gap):
    mat = Material(surface_energy=GAMMA)
    sim = Simulation(mat, dt=1e-11, **OPEN)
    sim.add_particles([[-RADIUS - gap / 2, 0, 0], [RADIUS + gap / 2, 0, 0]], [RADIUS, RADIUS])
    f = force_after_one_step(sim)
    r_eff = RADIUS / 2
    expected = mat.hamaker_constant * r_eff / (6 * (gap + mat.vdw_min_distance) ** 2)
    if gap == 0.0:  # touching: the JKR neck forms as well
        a = brentq(lambda a: a * a / r_eff - math.sqrt(4 * math.pi * a * GAMMA / mat.effective_modulus), 1e-9, 1e-5)
        expected = mat.hamaker_constant * r_eff / (6 * mat.vdw_min_distance**2) + 4 * math.sqrt(
            math.pi * a**3 * GAMMA * mat.effective_modulus)
    assert f[0, 0] == pytest.approx(expected, rel=1e-6)  # attraction pulls sphere 0 towards +x
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-9 * expected)


def test_no_attraction_beyond_d_max_or_without_surface_energy():
    for mat, gap in ((Material(surface_energy=GAMMA), 1.01e-6), (Material(), 1e-8)):
        sim = Simulation(mat, dt=1e-11, **OPEN)
        sim.add_particles([[-RADIUS - gap / 2, 0, 0], [RADIUS + gap / 2, 0, 0]], [RADIUS, RADIUS])
        assert np.all(force_after_one_step(sim) == 0.0)


def test_wall_van_der_waals_uses_r_eff_equal_radius_and_obeys_the_wall_switch():
    mat = Material(surface_energy=GAMMA)
    gap = 2e-8
    forces = []
    for cohesion in (True, False):
        sim = Simulation(mat, dt=1e-11, **OPEN)
        sim.add_wall(PlaneWall(z=0.0, cohesion=cohesion))
        sim.add_particles([[0, 0, RADIUS + gap]], [RADIUS])
        forces.append(force_after_one_step(sim)[0, 2])
    expected = mat.hamaker_constant * RADIUS / (6 * (gap + mat.vdw_min_distance) ** 2)
    assert -forces[0] == pytest.approx(expected, rel=1e-6)
    assert forces[1] == 0.0


def test_approaching_pair_snaps_into_contact_and_rests_at_the_jkr_equilibrium():
    mat = Material(surface_energy=GAMMA)
    e_star = mat.effective_modulus
    r_eff = RADIUS / 2
    sim = Simulation(mat, **OPEN)
    gap = 20e-9  # inside D_max, at rest: van der Waals pulls the spheres together
    sim.add_particles([[-RADIUS - gap / 2, 0, 0], [RADIUS + gap / 2, 0, 0]], [RADIUS, RADIUS])
    sim.run(3e-3)
    x = sim.positions[:, 0]
    overlap = 2 * RADIUS - (x[1] - x[0])

    def net_repulsion(xi):
        a = brentq(lambda a: a * a / r_eff - math.sqrt(4 * math.pi * a * GAMMA / e_star) - xi, 1e-9, 1e-4)
        hertz = 4 / 3 * e_star * math.sqrt(r_eff) * xi**1.5
        return hertz - 4 * math.sqrt(math.pi * a**3 * GAMMA * e_star) - mat.hamaker_constant * r_eff / (
            6 * mat.vdw_min_distance**2)

    xi_eq = brentq(net_repulsion, 1e-12, 1e-6, xtol=1e-20)
    assert overlap == pytest.approx(xi_eq, rel=1e-4)
    assert np.abs(sim.velocities).max() < 1e-9


@pytest.mark.parametrize("gap", [0.5e-6, 0.99e-6, 1.01e-6])
def test_wall_van_der_waals_holds_to_d_max_beside_a_particle_out_of_reach(gap):
    """A wall attracts a sphere up to D_max and not beyond, also with a particle far from
    the wall in the same kernel (for cohesive material only particles within reach of a
    wall enter the wall loop)."""
    mat = Material(surface_energy=GAMMA)
    sim = Simulation(mat, dt=1e-11, **OPEN)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_particles([[0, 0, RADIUS + gap], [10 * RADIUS, 0, 20 * RADIUS]], [RADIUS, RADIUS])
    f = force_after_one_step(sim)
    expected = mat.hamaker_constant * RADIUS / (6 * (gap + mat.vdw_min_distance) ** 2) if gap <= 1e-6 else 0.0
    assert np.all(f[1] == 0.0)
    assert -f[0, 2] == pytest.approx(expected, rel=1e-6, abs=1e-30)
