"""A simulation continued from ``get_state()`` is bit-identical to the original (issue 17).

The run: a cohesive powder falling onto a cohesive substrate in front of a moving blade,
with particles leaving past x_max (removals) and frequent list rebuilds. At more than 50
points, some chosen just before and just after a rebuild, the state is copied into a
clone (through the checkpoint file format, as a resumed run reads it) and both are stepped
300 steps, the original in uneven chunks, the clone in one call: positions, velocities and
spins must be equal bit for bit.
"""

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine import BladeWall, PlaneWall, Simulation
from powderbed.scenarios.checkpoint import read_checkpoint, write_checkpoint

LOCKSTEP_STEPS = 300
CHUNKS = (1, 7, 50, 13, 229)  # sums to LOCKSTEP_STEPS


def spreading_like_run(seed: int = 3, material: Material = Material(surface_energy=5e-4)) -> Simulation:
    rng = np.random.default_rng(seed)
    n = 160
    radii = rng.uniform(6e-6, 30e-6, n)
    length, width = 0.6e-3, 0.2e-3
    sim = Simulation(material, box_lo=(0, 0, 0), box_hi=(length, width, 0.6e-3),
                     periodic=(False, True, False), threads=1)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_wall(BladeWall(x_front=0.05e-3, z_bottom=40e-6, thickness=0.1e-3, velocity=0.05))
    sim.set_removal(x_max=length, z_min=-1e-4)
    # a loose random cloud, moving towards +x so that some leave past x_max
    from powderbed.scenarios.generation import place_without_overlap
    positions = place_without_overlap(radii, np.array([0.1e-3, 0, 0]), np.array([length, width, 0.5e-3]), rng)
    velocities = rng.normal(0.0, 0.03, (n, 3)) + np.array([0.08, 0.0, -0.05])
    sim.add_particles(positions, radii, velocities=velocities)
    return sim


def clone(sim: Simulation, tmp_path) -> Simulation:
    path = write_checkpoint(tmp_path / "state.h5", {"engine": sim.get_state()})
    return Simulation.from_state(read_checkpoint(path)["engine"], threads=1)


def assert_same(a: Simulation, b: Simulation, where: str) -> None:
    assert a.step_count == b.step_count and a.time == b.time, where
    for name in ("ids", "positions", "velocities", "angular_velocities"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and np.array_equal(x, y), f"{name} differ {where}"
    assert a.removed_by_bound == b.removed_by_bound, where


def steps_to_next_rebuild(sim: Simulation, tmp_path, limit: int = 400) -> int | None:
    probe = clone(sim, tmp_path)
    start = probe.rebuild_count
    for k in range(1, limit + 1):
        probe.step(1)
        if probe.rebuild_count != start:
            return k
    return None


def test_resume_from_state_is_bit_identical_through_rebuilds_and_removals(tmp_path):
    sim = spreading_like_run()
    sim.step(20)
    points = 0
    rebuild_points = 0
    removed_before = sim.removed_count
    while points < 52:
        if points % 3 == 1:
            # just before (1 step) or just after a rebuild
            k = steps_to_next_rebuild(sim, tmp_path)
            if k is not None:
                sim.step(k - 1 if points % 2 else k)
                rebuild_points += 1
        other = clone(sim, tmp_path)
        for chunk in CHUNKS:
            sim.step(chunk)
        other.step(LOCKSTEP_STEPS)
        assert_same(sim, other, f"after resume point {points} (step {sim.step_count})")
        points += 1
    assert rebuild_points >= 15
    assert sim.rebuild_count > 60
    assert sim.removed_count > removed_before, "the run must include removals"


@pytest.mark.parametrize("gamma", [0.0, 5e-4], ids=["dry", "cohesive"])
def test_resume_with_rolling_and_twisting_resistance_is_bit_identical(tmp_path, gamma):
    # their history (rows 3-6 of the springs, pairs and walls) travels through the state too
    sim = spreading_like_run(material=Material(surface_energy=gamma, rolling_friction=0.2, twisting_resistance=True))
    sim.step(20)
    rebuild_points = 0
    for point in range(8):
        if point % 2:
            k = steps_to_next_rebuild(sim, tmp_path)
            if k is not None:
                sim.step(k - 1 if point % 4 == 1 else k)
                rebuild_points += 1
        other = clone(sim, tmp_path)
        for chunk in CHUNKS:
            sim.step(chunk)
        other.step(LOCKSTEP_STEPS)
        assert_same(sim, other, f"after resume point {point} (step {sim.step_count})")
    assert rebuild_points >= 2
    assert sim._list.spring.shape[0] == 7 and np.any(sim._list.spring[3:] != 0)
    assert sim._p.wall_spring.shape[2] == 7
    if gamma > 0:  # the cohesive powder stays stuck to the substrate, with its rolling springs
        assert np.any(sim._p.wall_spring[:, :, 3:] != 0)


def test_time_does_not_depend_on_how_steps_are_split():
    a = spreading_like_run()
    b = spreading_like_run()
    a.step(1000)
    for _ in range(1000):
        b.step(1)
    assert a.time == b.time == pytest.approx(1000 * a.dt, rel=1e-15)
    assert np.array_equal(a.positions, b.positions)
