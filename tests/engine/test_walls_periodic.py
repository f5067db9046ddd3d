"""Blade geometry and motion, and the periodic boundary (SPEC 2.5)."""

import math

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine import BladeWall, PlaneWall, Simulation
from powderbed.engine.walls import KIND_BLADE, KIND_PLANE, may_touch, wall_contact

RADIUS = 20e-6


def test_blade_contact_is_through_the_closest_point_of_its_cross_section():
    geometry = np.array([1e-3, 100e-6, 0.5e-3])  # x_front, z_bottom, thickness
    r = RADIUS
    # in front of the front face
    xi, nx, ny, nz = wall_contact(KIND_BLADE, geometry, 1e-3 + 15e-6, 0.3, 200e-6, r)
    assert (xi, nx, ny, nz) == pytest.approx((5e-6, 1.0, 0.0, 0.0))
    # below the bottom face
    xi, nx, ny, nz = wall_contact(KIND_BLADE, geometry, 0.8e-3, 0.0, 100e-6 - 18e-6, r)
    assert (xi, nx, ny, nz) == pytest.approx((2e-6, 0.0, 0.0, -1.0))
    # diagonally off the front-bottom edge
    d = 19e-6
    xi, nx, ny, nz = wall_contact(KIND_BLADE, geometry, 1e-3 + d / math.sqrt(2), 0.0, 100e-6 - d / math.sqrt(2), r)
    assert (xi, nx, ny, nz) == pytest.approx((1e-6, 1 / math.sqrt(2), 0.0, -1 / math.sqrt(2)))
    # behind the back face
    xi, nx, ny, nz = wall_contact(KIND_BLADE, geometry, 0.5e-3 - 19.5e-6, 0.0, 300e-6, r)
    assert (xi, nx, ny, nz) == pytest.approx((0.5e-6, -1.0, 0.0, 0.0))


@pytest.mark.parametrize("kind", [KIND_PLANE, KIND_BLADE])
def test_the_cheap_near_test_misses_no_sphere_within_reach(kind):
    """``may_touch`` (the wall pass's pre-test, without a square root) says True wherever
    ``wall_contact`` puts the sphere within reach, and False well beyond it, including spheres
    placed a rounding error from the edge of reach."""
    geometry = np.array([0.0, 100e-6, 0.5e-3]) if kind == KIND_BLADE else np.array([0.0, 0.0, 0.0])
    rng = np.random.default_rng(7)
    reach = 1.3e-6
    angles = rng.uniform(-math.pi, 0.5 * math.pi, 4000)
    radii = rng.uniform(5e-6, 30e-6, 4000)
    # distances from the front-bottom edge (blade) or heights (plane) straddling radius + reach
    gaps = (radii + reach) * (1.0 + rng.choice([-1e-15, 0.0, 1e-15, 1e-3, -1e-3, 0.5], 4000))
    within = far = 0
    for a, r, g in zip(angles, radii, gaps):
        if kind == KIND_BLADE:
            x, z = g * math.cos(a), 100e-6 + g * math.sin(a)
        else:
            x, z = 0.0, g
        xi = wall_contact(kind, geometry, x, 0.0, z, r)[0]
        near = may_touch(kind, geometry, x, z, r, reach)
        if xi > -reach:
            within += 1
            assert near, (x, z, r, xi)
        elif xi < -reach - 1e-9:
            far += 1
            assert not near, (x, z, r, xi)
    assert within > 1000 and far > 500


def resting_sphere(material, radius, x, blade=None):
    sim = Simulation(material, box_lo=(-1e-3, 0, -1e-3), box_hi=(2e-3, 0.2e-3, 1e-3), periodic=(False, True, False))
    sim.add_wall(PlaneWall(z=0.0, cohesion=False))
    m = material.particle_mass(radius)
    xi_eq = (m * 9.81 / (4 / 3 * material.effective_modulus * math.sqrt(radius))) ** (2 / 3)
    sim.add_particles([[x, 0.1e-3, radius - xi_eq]], [radius])
    if blade is not None:
        sim.add_wall(blade)
    return sim


def test_moving_blade_pushes_a_resting_sphere():
    mat = Material()
    x0 = 0.2e-3
    blade = BladeWall(x_front=x0 - RADIUS - 5e-6, z_bottom=0.3 * RADIUS, thickness=0.5e-3, velocity=0.01,
                      cohesion=False)
    sim = resting_sphere(mat, RADIUS, x0, blade)
    sim.run(5e-3)
    front = sim.walls[1].x_front
    assert front == pytest.approx(blade.x_front + 0.01 * sim.time, rel=1e-9)
    x = sim.positions[0, 0]
    assert x - front > 0.95 * RADIUS  # in front of the blade, not through it
    assert x - x0 > 0.01 * sim.time - 5e-6 - 0.05 * RADIUS  # carried along over the blade's travel


def test_sphere_smaller_than_the_gap_passes_under_the_blade():
    mat = Material()
    x0 = 0.2e-3
    blade = BladeWall(x_front=x0 - 30e-6, z_bottom=2.5 * RADIUS, thickness=50e-6, velocity=0.05)
    with_blade = resting_sphere(mat, RADIUS, x0, blade)
    without = resting_sphere(mat, RADIUS, x0)
    with_blade.run(3e-3)
    without.run(3e-3)
    assert with_blade.walls[1].x_front - blade.thickness > x0 + RADIUS  # the blade has passed
    np.testing.assert_array_equal(with_blade.positions, without.positions)
    np.testing.assert_array_equal(with_blade.velocities, without.velocities)


def test_particle_crossing_the_periodic_boundary_wraps():
    width = 0.3e-3
    sim = Simulation(Material(), box_lo=(0, 0, 0), box_hi=(1e-3, width, 1e-3), gravity=(0, 0, 0))
    sim.add_particles([[0.5e-3, width - 1e-6, 0.5e-3]], [RADIUS], velocities=[[0, 0.1, 0]])
    sim.run(1e-4)  # travels 10 um
    assert sim.positions[0, 1] == pytest.approx(0.1 * sim.time - 1e-6, rel=1e-9)


def test_collision_across_the_periodic_boundary_equals_one_inside_the_box():
    width = 0.3e-3
    mat = Material(friction=0.3)
    results = []
    for y_centre in (0.0, width / 2):  # contact point on the boundary, or in the middle
        sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(1e-3, width, 1e-3), gravity=(0, 0, 0))
        gap = 0.2e-6
        sim.add_particles([[0.5e-3, y_centre - RADIUS - gap / 2, 0.5e-3], [0.5e-3 + 5e-6, y_centre + RADIUS + gap / 2,
                                                                           0.5e-3]],
                          [RADIUS, RADIUS], velocities=[[0, 0.02, 0.003], [0.001, -0.02, 0]])
        sim.run(3e-4)
        results.append(np.concatenate([sim.velocities.ravel(), sim.angular_velocities.ravel()]))
    assert np.abs(results[0][:6]).max() > 0
    np.testing.assert_allclose(results[0], results[1], rtol=0, atol=1e-9 * np.abs(results[1]).max())
