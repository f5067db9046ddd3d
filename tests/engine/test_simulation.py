"""The Simulation API: stability guard, checkpoints, threads, removal, contact history, input errors."""

import copy
import math

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine import BladeWall, PlaneWall, Simulation, SimulationUnstable
from powderbed.io.frame import ParticleFrame


def small_pour(threads=None, cohesion=1e-4, n=48, seed=3):
    """Particles on a jittered lattice falling onto the floor, a blade moving through them."""
    rng = np.random.default_rng(seed)
    width = 0.25e-3
    sim = Simulation(Material(surface_energy=cohesion), box_lo=(0, 0, 0), box_hi=(0.6e-3, width, 1e-3),
                     threads=threads)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_wall(BladeWall(x_front=0.02e-3, z_bottom=30e-6, thickness=0.05e-3, velocity=0.05))
    side = int(math.ceil((n / 2) ** 0.5))
    grid = np.array([(i, j, k) for k in range(2) for j in range(side) for i in range(side)][:n], dtype=float)
    pos = np.empty((n, 3))
    pos[:, 0] = 0.1e-3 + grid[:, 0] * 42e-6
    pos[:, 1] = grid[:, 1] * 42e-6
    pos[:, 2] = 21e-6 + grid[:, 2] * 42e-6
    pos += rng.uniform(-1e-6, 1e-6, pos.shape)
    sim.add_particles(pos, rng.uniform(12e-6, 20e-6, n), velocities=rng.normal(0, 0.05, (n, 3)))
    return sim


def test_instability_guard_names_the_fix_for_a_too_large_time_step():
    mat = Material()
    r = 20e-6
    dt = 30 * mat.default_time_step(r)
    sim = Simulation(mat, box_lo=(-1e-3,) * 3, box_hi=(1e-3,) * 3, periodic=(False,) * 3, dt=dt, gravity=(0, 0, 0))
    sim.add_particles([[-r - 1e-7, 0, 0], [r + 1e-7, 0, 0]], [r, r], velocities=[[0.5, 0, 0], [-0.5, 0, 0]])
    with pytest.raises(SimulationUnstable) as err:
        sim.run(1e-3)
    message = str(err.value)
    assert "smaller time step" in message
    assert f"dt = {dt:.4g} s" in message
    assert f"dt = {mat.default_time_step(r):.4g} s" in message


def test_energy_guard_fires_when_kinetic_energy_exceeds_the_available_energy():
    # a free fall without a floor gains more than the energy available above the lowest
    # particle's bottom (m g R at the start); with the limit at 2 x that the guard must fire
    r = 20e-6
    sim = Simulation(Material(), box_lo=(-1e-3,) * 3, box_hi=(1e-3,) * 3, periodic=(False,) * 3,
                     energy_growth_limit=2.0)
    sim.add_particles([[0, 0, 0]], [r])
    with pytest.raises(SimulationUnstable, match="kinetic energy grew") as err:
        sim.run(0.02)
    fall = 0.5 * 9.81 * sim.time**2
    assert 2 * r < fall < 2 * r + 9.81 * sim.time * 100 * sim.dt  # fired within one check interval
    assert "smaller time step" in str(err.value)


def test_continuation_from_state_is_bit_identical():
    reference = small_pour(threads=1)
    reference.step(600)
    first = small_pour(threads=1)
    first.step(300)
    state = copy.deepcopy(first.get_state())
    assert (state["pair_flags"] != 0).any()  # contact history is part of the state
    resumed = Simulation.from_state(state, threads=1)
    resumed.step(300)
    for name in ("positions", "velocities", "angular_velocities", "ids", "radii"):
        np.testing.assert_array_equal(getattr(resumed, name), getattr(reference, name))
    assert resumed.step_count == reference.step_count == 600
    assert reference.rebuild_count > 2 and resumed.rebuild_count == reference.rebuild_count
    assert resumed.time == pytest.approx(reference.time, rel=1e-14)
    assert resumed.walls == reference.walls


def test_results_do_not_depend_on_the_thread_count():
    one = small_pour(threads=1)
    two = small_pour(threads=2)
    one.step(400)
    two.step(400)
    scale = np.abs(one.velocities).max()
    np.testing.assert_allclose(two.positions, one.positions, rtol=0, atol=1e-15)
    np.testing.assert_allclose(two.velocities, one.velocities, rtol=0, atol=1e-9 * scale)


def test_the_trajectory_depends_on_the_chunk_count_only_not_on_the_threads_that_run_the_chunks():
    # 6 chunks on 1 thread and 3 chunks each on 2 threads are the same arithmetic, bit for bit
    # (each chunk has its own force buffer, summed in chunk order), however the chunks are scheduled
    serial = small_pour(threads=1)
    serial.chunks_per_thread = 6
    parallel = small_pour(threads=2)
    parallel.chunks_per_thread = 3
    plain = small_pour(threads=1)
    for sim in (serial, parallel, plain):
        sim.step(400)
    assert serial.rebuild_count > 2
    for name in ("positions", "velocities", "angular_velocities"):
        np.testing.assert_array_equal(getattr(parallel, name), getattr(serial, name))
    # more chunks change only the order of the force sums: round-off, not physics
    np.testing.assert_allclose(serial.positions, plain.positions, rtol=0, atol=1e-15)


def test_a_state_keeps_the_chunk_count_so_the_resume_is_bit_identical():
    reference = small_pour(threads=1)
    reference.chunks_per_thread = 4
    reference.step(400)
    first = small_pour(threads=1)
    first.chunks_per_thread = 4
    first.step(200)
    resumed = Simulation.from_state(copy.deepcopy(first.get_state()), threads=1)
    assert resumed.chunks_per_thread == 4
    resumed.step(200)
    np.testing.assert_array_equal(resumed.positions, reference.positions)
    np.testing.assert_array_equal(resumed.velocities, reference.velocities)


@pytest.mark.parametrize("value", [0, -1, 65, 2.0, None])
def test_a_chunk_count_per_thread_outside_1_to_64_is_refused(value):
    sim = small_pour(threads=1)
    with pytest.raises(ValueError, match="chunks_per_thread"):
        sim.chunks_per_thread = value


def test_particles_leaving_the_removal_bounds_are_removed_and_counted():
    sim = Simulation(Material(), box_lo=(0, 0, -1e-3), box_hi=(1e-3, 1e-3, 1e-3))
    ids = sim.add_particles([[0.2e-3, 0.5e-3, 10e-6], [0.5e-3, 0.5e-3, 30e-6], [0.8e-3, 0.5e-3, 300e-6]],
                            [20e-6] * 3, velocities=[[0, 0, 0], [1.0, 0, 0], [0, 0, 0]])
    sim.set_removal(x_max=0.9e-3, z_min=0.0)
    sim.run(2e-3)  # falling 20 um from rest without a floor; the second one crosses x_max
    assert sim.removed_count == 2
    np.testing.assert_array_equal(sim.ids, [ids[2]])


def test_the_rebuild_finds_an_escaped_particle_as_numpy_does():
    """``state.all_inside`` (the rebuild's fast removal test) agrees with the numpy test it guards, on the
    bounds themselves, just past them, at infinite bounds and with a NaN coordinate (inside, as numpy has it)."""
    from powderbed.engine.state import all_inside

    lo, hi = np.array([0.0, -np.inf, -1e-4]), np.array([1e-3, np.inf, 1e-3])
    rng = np.random.default_rng(1)
    base = rng.uniform(0.0, 0.9e-3, (200, 3))
    cases = {"inside": base.copy()}
    edits = {"on x_max": (17, 0, 1e-3), "on z_min": (5, 2, -1e-4), "past x_max": (17, 0, np.nextafter(1e-3, 1)),
             "past z_min": (199, 2, np.nextafter(-1e-4, -1)), "NaN": (3, 1, np.nan), "far y": (8, 1, 1e300)}
    for name, (i, d, value) in edits.items():
        cases[name] = base.copy()
        cases[name][i, d] = value
    for name, positions in cases.items():
        expected = not np.any((positions < lo) | (positions > hi))
        assert all_inside(positions, lo, hi) == expected, name
    assert not all_inside(cases["past x_max"], lo, hi) and all_inside(cases["on x_max"], lo, hi)


def test_tangential_spring_survives_rebuilds_and_removal_of_other_particles():
    # a sphere rolling down an incline is held by a static tangential spring; losing it would make it slip
    mat = Material()
    theta = math.atan(0.2)
    r = 20e-6

    def incline(remove_neighbour):
        sim = Simulation(mat, box_lo=(-1e-3, 0, -1e-3), box_hi=(1e-3, 1e-3, 1e-3),
                         gravity=(9.81 * math.sin(theta), 0, -9.81 * math.cos(theta)), dt=5e-7)
        sim.add_wall(PlaneWall(z=0.0, cohesion=False))
        xi_eq = (mat.particle_mass(r) * 9.81 * math.cos(theta) / (4 / 3 * mat.effective_modulus * math.sqrt(r))) ** (
            2 / 3)
        ids = sim.add_particles([[0, 0.5e-3, r - xi_eq], [0, 0.2e-3, 0.5e-3], [0.5e-3, 0.8e-3, 0.5e-3]],
                                [r, r, r])
        sim.step(400)
        if remove_neighbour:
            sim.remove_particles(ids[1:2])
        sim.step(400)
        return sim

    kept, removed = incline(False), incline(True)
    assert removed.n_particles == 2 and kept.n_particles == 3
    np.testing.assert_allclose(removed.positions[0], kept.positions[0], rtol=1e-13)
    np.testing.assert_allclose(removed.velocities[0], kept.velocities[0], rtol=1e-10)
    v, w = removed.velocities[0, 0], removed.angular_velocities[0, 1]
    assert v == pytest.approx(w * r, rel=1e-3)  # still rolling without slip


def test_frame_and_time_step_report():
    sim = small_pour(n=10)
    rep = sim.time_step_report()
    assert rep["dt_over_rayleigh"] == pytest.approx(0.2)
    assert rep["dt_over_hertz_contact"] == pytest.approx(sim.dt / sim.material.hertz_contact_time(
        sim.radii.min(), sim.radii.min(), 0.1))
    sim.step(5)
    frame = sim.to_frame()
    assert isinstance(frame, ParticleFrame)
    np.testing.assert_array_equal(frame.ids, np.arange(10))
    np.testing.assert_array_equal(frame.positions, sim.positions)
    assert frame.time == sim.time and frame.metadata["material"]["surface_energy"] == 1e-4


@pytest.mark.parametrize("call, match", [
    (lambda s: s.add_particles(np.zeros((2, 2)), [1e-5, 1e-5]), "positions must have shape"),
    (lambda s: s.add_particles(np.zeros((1, 3)), [-1e-5]), "radii must be positive"),
    (lambda s: s.add_particles(np.full((1, 3), np.nan), [1e-5]), "positions contains non-finite"),
    (lambda s: setattr(s, "dt", -1.0), "dt = -1.0 must be a positive"),
    (lambda s: setattr(s, "threads", 0), "threads = 0 must be an integer"),
    (lambda s: s.set_wall_velocity(s.add_wall(PlaneWall()), 0.01), "is not a BladeWall"),
    (lambda s: s.set_removal(y_max=1.0), "the y axis is periodic"),
    (lambda s: s.remove_particles([99]), "unknown particle ids"),
    (lambda s: s.run(1e-3), "no particles"),
    (lambda s: (s.add_particles([[0, 0, 0], [15e-6, 0, 0]], [10e-6, 10e-6]), s.run(1e-6)), "overlap by 0.5"),
])
def test_bad_input_gives_one_clear_error(call, match):
    sim = Simulation(Material(), box_lo=(0, 0, 0), box_hi=(1e-3, 1e-3, 1e-3), dt=1e-7)
    with pytest.raises(ValueError, match=match):
        call(sim)
