"""The particles near a wall are listed once per list build (``forces.list_wall_candidates``).

The per-particle kernel tests only the listed candidates with ``near_a_wall``. That is exact only if
every particle that can be near a wall before the next listing is a candidate: the list is taken from
the reference positions (every position until the next list build is within half the skin of them)
and the walls as they stand, and taken again once a blade has moved farther than its margin.
"""

import math

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine import BladeWall, PlaneWall, Simulation
from powderbed.engine.forces import every_particle_a_candidate, list_wall_candidates, near_a_wall
from powderbed.engine.walls import KIND_BLADE, KIND_PLANE
from powderbed.scenarios.generation import place_without_overlap

HALF_SKIN = 1.1e-6
REACH = 0.4e-6
TRAVEL = 1.1e-6


def kinematics(positions, radii):
    kin = np.zeros((len(radii), 10))
    kin[:, :3] = positions
    kin[:, 3] = radii
    return kin


def test_every_particle_near_a_wall_later_is_a_candidate_now():
    """Spheres whose reference positions lie at the edge of the widened reach are moved half the
    skin towards the walls, and the blade by up to its margin: all those then near a wall were
    candidates, in the chunks' order, and the candidates are far fewer than the particles."""
    rng = np.random.default_rng(11)
    n = 6000
    radii = rng.uniform(6e-6, 30e-6, n)
    kind = np.array([KIND_PLANE, KIND_BLADE])
    geometry = np.array([[0.0, 0.0, 0.0], [1e-3, 100e-6, 0.5e-3]])  # substrate z = 0; blade front, bottom, thickness
    # reference positions: a third just above the substrate, a third just off the blade's front face or
    # its front-bottom edge, a third anywhere; gaps straddling reach + half skin (+ travel at the blade)
    third = n // 3
    reference = np.column_stack([rng.uniform(0.0, 2e-3, n), rng.uniform(0.0, 0.2e-3, n), rng.uniform(0.0, 0.5e-3, n)])
    plane_gap = (REACH + HALF_SKIN) * (1.0 + rng.choice([-1e-3, -1e-9, 0.0, 1e-9, 1e-3, 0.3], third))
    reference[:third, 2] = radii[:third] + plane_gap
    blade_gap = radii[third:2 * third] + (REACH + HALF_SKIN + TRAVEL) * (
        1.0 + rng.choice([-1e-3, -1e-9, 0.0, 1e-9, 1e-3, 0.3], third))
    angle = rng.uniform(-0.5 * math.pi, 0.0, third)
    reference[third:2 * third, 0] = 1e-3 + blade_gap * np.cos(angle)
    reference[third:2 * third, 2] = 100e-6 + blade_gap * np.sin(angle)
    # now: each moved by half the skin, towards the wall it is near (the others at random)
    direction = rng.normal(size=(n, 3))
    direction[:third] = (0.0, 0.0, -1.0)
    direction[third:2 * third, 0] = -np.cos(angle)
    direction[third:2 * third, 1] = 0.0
    direction[third:2 * third, 2] = -np.sin(angle)
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    positions = reference + HALF_SKIN * (1.0 - 1e-12) * direction
    flags = np.zeros((n, 2), np.uint8)
    far_with_history = np.flatnonzero(reference[:, 2] > 300e-6)[:25]
    flags[far_with_history, 0] = 1  # history at the substrate: a candidate wherever it is
    part_bounds = np.array([0, 1000, 2500, 2501, 4200, n], dtype=np.int64)
    candidates = np.full(n, -1, np.int64)
    counts = np.zeros(len(part_bounds) - 1, np.int64)
    kin_now = kinematics(positions, radii)
    list_wall_candidates(kinematics(reference, radii), reference, part_bounds, kind, geometry, flags, REACH, HALF_SKIN,
                         TRAVEL, np.array([False, True, False]), candidates, counts)
    listed = set()
    for c in range(len(part_bounds) - 1):
        lo, hi = part_bounds[c], part_bounds[c + 1]
        chunk = candidates[lo:lo + counts[c]]
        assert np.all((chunk >= lo) & (chunk < hi)) and np.all(np.diff(chunk) > 0), f"chunk {c}"
        listed.update(chunk.tolist())
    assert listed.issuperset(far_with_history.tolist())
    near_now = 0
    for shift in (0.0, TRAVEL * (1.0 - 1e-12), -TRAVEL * (1.0 - 1e-12)):
        moved = geometry.copy()
        moved[1, 0] += shift
        for i in range(n):
            if near_a_wall(i, kin_now, kind, moved, flags, REACH):
                near_now += 1
                assert i in listed, (i, shift, reference[i], positions[i], radii[i])
    assert near_now > 2500  # the edge cases are exercised
    assert len(listed) < 0.8 * n  # and the list leaves out the particles far from every wall


@pytest.mark.parametrize("periodic", [(True, True, False), (False, True, True)])
def test_every_particle_is_a_candidate_across_a_periodic_x_or_z(periodic):
    n = 50
    kin = kinematics(np.full((n, 3), 0.4e-3), np.full(n, 10e-6))
    part_bounds = np.array([0, 20, n], dtype=np.int64)
    candidates = np.zeros(n, np.int64)
    counts = np.zeros(2, np.int64)
    list_wall_candidates(kin, kin[:, :3].copy(), part_bounds, np.array([KIND_PLANE]), np.zeros((1, 3)),
                         np.zeros((n, 1), np.uint8), REACH, HALF_SKIN, TRAVEL, np.array(periodic), candidates, counts)
    expected, expected_counts = every_particle_a_candidate(part_bounds)
    np.testing.assert_array_equal(counts, expected_counts)
    np.testing.assert_array_equal(candidates, expected)


def spread(blade_travel_per_half_skin: float, gamma: float) -> Simulation:
    """Falling powder in front of a fast blade over a substrate (both cohesive when gamma > 0)."""
    rng = np.random.default_rng(5)
    n = 300
    radii = rng.uniform(6e-6, 30e-6, n)
    length, width = 0.7e-3, 0.2e-3
    sim = Simulation(Material(surface_energy=gamma), box_lo=(0, 0, 0), box_hi=(length, width, 0.4e-3),
                     periodic=(False, True, False), threads=2)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_wall(BladeWall(x_front=0.05e-3, z_bottom=25e-6, thickness=0.1e-3, velocity=0.4))
    sim.set_removal(x_max=length, z_min=-1e-4)
    positions = place_without_overlap(radii, np.array([0.06e-3, 0, 0]), np.array([length, width, 0.25e-3]), rng)
    sim.add_particles(positions, radii, velocities=rng.normal(0.0, 0.02, (n, 3)) + np.array([0.0, 0.0, -0.4]))
    sim._blade_travel_per_half_skin = blade_travel_per_half_skin
    return sim


@pytest.mark.parametrize("gamma", [0.0, 5e-4])
def test_listing_the_particles_near_a_wall_changes_no_bit(gamma):
    """The run with the candidates listed per list build (and per half skin of blade travel, or per
    thousandth of it) equals, bit for bit, the run that tests every particle at every step."""
    runs = {margin: spread(margin, gamma) for margin in (math.inf, 1.0, 1e-3)}
    touched = np.zeros(2, np.int64)  # most particles with history at the substrate, at the blade
    for _ in range(12):
        for sim in runs.values():
            sim.step(250)
        reference = runs[math.inf]
        touched = np.maximum(touched, np.count_nonzero(reference._p.wall_flags, axis=0))
        for margin, sim in runs.items():
            for name in ("ids", "positions", "velocities", "angular_velocities"):
                assert np.array_equal(getattr(sim, name), getattr(reference, name)), (margin, name, sim.step_count)
    assert touched[0] > 30 and touched[1] > 5, touched  # the walls took part
    assert runs[1.0].rebuild_count > 10
