"""The default time step is stable for every contact, and the guards know adhesion (issue 17).

The smallest particles of the default PSD (12 um) bonded by JKR adhesion are heavily
overdamped: their dashpots exceed what an explicit step of the default dt can integrate
(c dt / m_c ~ 4.5 for the tangential dashpot of a 12 um pair), which made bonded pairs gain
energy. The dashpots are capped at kappa m_c / dt (``laws.NORMAL_DAMPING_RATE_LIMIT``,
``laws.TANGENTIAL_DAMPING_RATE_LIMIT``).
"""

import math

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine import PlaneWall, Simulation, SimulationUnstable
from powderbed.engine.laws import (
    N_PARAMETERS,
    NORMAL_DAMPING_RATE_LIMIT,
    TANGENTIAL_MASS_FRACTION,
    adhesive_equilibrium_overlap,
    hertz_normal_force,
    largest_stable_time_step,
    law_parameters,
)

R12 = 6e-6  # m, radius of the smallest particle of the default PSD
SIDE = 2e-4  # m, box


def bonded(gamma, on_wall, dt_factor=1.0, tangential_speed=2e-4, at_equilibrium=False):
    """A 12 um sphere touching another one (or the substrate), sliding tangentially, no gravity."""
    mat = Material(surface_energy=gamma)
    sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(SIDE, SIDE, SIDE), periodic=(True, True, False),
                     gravity=(0, 0, 0), threads=1)
    r_eff = R12 if on_wall else R12 / 2
    xi = adhesive_equilibrium_overlap(r_eff, gamma, mat.effective_modulus) if at_equilibrium else 0.0
    if on_wall:
        sim.add_wall(PlaneWall(z=0.0))
        sim.add_particles([[SIDE / 2, SIDE / 2, R12 - xi]], [R12], velocities=[[tangential_speed, 0, 0]])
    else:
        z = SIDE / 2
        sim.add_particles([[SIDE / 2, SIDE / 2, z], [SIDE / 2, SIDE / 2, z + 2 * R12 - xi]], [R12, R12],
                          velocities=[[tangential_speed / 2, 0, 0], [-tangential_speed / 2, 0, 0]])
    sim.dt = sim.dt * dt_factor
    return sim


def run_energies(sim, duration=2e-3, samples=200):
    energies = [sim.kinetic_energy()]
    every = max(1, int(round(duration / sim.dt / samples)))
    sim.run(duration, callback=lambda s: energies.append(s.kinetic_energy()), callback_every=every)
    return np.array(energies)


def relative_sliding_speed(sim, on_wall):
    """|v_t| at the contact point (m/s): 0 once the pair rolls or moves as a rigid body."""
    v, w, x = sim.velocities, sim.angular_velocities, sim.positions
    if on_wall:
        return float(np.linalg.norm(v[0, :2] + np.cross(w[0], [0, 0, -R12])[:2]))
    d = x[1] - x[0]
    n = d / np.linalg.norm(d)
    arm = 0.5 * np.linalg.norm(d)  # the engine's lever arms R - xi/2
    rel = v[0] - v[1] + np.cross(w[0], arm * n) + np.cross(w[1], arm * n)
    return float(np.linalg.norm(rel - rel.dot(n) * n))


@pytest.mark.parametrize("on_wall", [False, True], ids=["pair", "pair-with-wall"])
@pytest.mark.parametrize("gamma", [1e-4, 5e-4])
@pytest.mark.parametrize("at_equilibrium", [False, True], ids=["touching", "at-equilibrium"])
def test_bonded_smallest_particles_settle_at_the_default_time_step(gamma, on_wall, at_equilibrium):
    speed = 1e-4 if at_equilibrium else 2e-4
    sim = bonded(gamma, on_wall, tangential_speed=speed, at_equilibrium=at_equilibrium)
    energies = run_energies(sim)  # default energy guard: it must not trip (snap-in releases energy)
    if at_equilibrium:
        assert energies.max() < 1.01 * energies[0]  # no energy comes in
    # after the first touch the energy only decays (it grew 4-85 x before the dashpot cap)
    late = energies[len(energies) // 4:]
    assert np.all(np.diff(late) <= 1e-3 * late[0])
    # the sliding stops: the pair ends rolling as a rigid dimer (or the sphere rolls on the wall)
    assert relative_sliding_speed(sim, on_wall) < 1e-3 * speed
    # and ends where a four times finer step ends (rigid-body energy of the rolling motion)
    fine = run_energies(bonded(gamma, on_wall, dt_factor=0.25, tangential_speed=speed, at_equilibrium=at_equilibrium))
    assert energies[-1] == pytest.approx(fine[-1], rel=0.02)


def test_the_dashpots_are_capped_at_kappa_m_eff_over_dt():
    mat = Material()
    dt = 3e-7
    prm = law_parameters(mat, dt)
    m = mat.particle_mass(R12)
    m_eff = m / 2
    cap = NORMAL_DAMPING_RATE_LIMIT * m_eff / dt
    e_star, a_n = mat.effective_modulus, mat.normal_dissipation
    xi = 0.02 * R12
    s = math.sqrt(R12 / 2 * xi)
    elastic = 4 / 3 * e_star * s * xi
    raw = 2 * a_n * e_star * s
    assert raw > 1.5 * cap  # the smallest bonded pair needs the cap at this dt
    assert hertz_normal_force(xi, 1e-3, s, e_star, a_n, cap) == pytest.approx(elastic + cap * 1e-3, rel=1e-12)
    assert hertz_normal_force(xi, 1e-3, s, e_star, a_n) == pytest.approx(elastic + raw * 1e-3, rel=1e-12)
    # a median pair's dashpot is below the cap: SPEC 2.1 unchanged
    r = 18.5e-6
    big_cap = NORMAL_DAMPING_RATE_LIMIT * mat.particle_mass(r) / 2 / dt
    assert 2 * a_n * e_star * math.sqrt(r / 2 * 0.005 * r) < big_cap
    assert TANGENTIAL_MASS_FRACTION == pytest.approx(1 / (1 + 2.5))
    assert len(prm) == N_PARAMETERS and all(isinstance(v, float) for v in prm)


def test_sticking_collision_does_not_trip_the_energy_guard():
    # a 37 um pair at gamma = 0.5 mJ/m^2 approaching at 0.1 mm/s: the adhesion releases far
    # more energy than the pair brings, and the pair sticks
    mat = Material(surface_energy=5e-4)
    r = 18.5e-6
    sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(1e-3, 1e-3, 1e-3), periodic=(True, True, False),
                     gravity=(0, 0, 0), threads=1)
    gap = 0.05e-6
    c = 0.5e-3
    sim.add_particles([[c, c, c - r - gap / 2], [c, c, c + r + gap / 2]], [r, r],
                      velocities=[[0, 0, 5e-5], [0, 0, -5e-5]])
    sim.run(3e-3)
    x = sim.positions
    assert np.linalg.norm(x[1] - x[0]) < 2 * r  # stuck in contact


def test_resting_bonded_pair_is_measured_beyond_its_equilibrium_overlap():
    # resting at the adhesive equilibrium (2 % of R) passes a 1 % guard; pressed 2 % deeper, it stops
    sim = bonded(5e-4, on_wall=False, tangential_speed=0.0, at_equilibrium=True)
    sim.max_overlap_fraction = 0.01
    sim.run(2e-4)
    pressed = bonded(5e-4, on_wall=False, tangential_speed=0.0, at_equilibrium=True)
    pressed.max_overlap_fraction = 0.01
    x = pressed.positions
    pressed.remove_particles(pressed.ids)
    pressed.add_particles([x[0], x[1] - [0, 0, 0.02 * R12]], [R12, R12])
    with pytest.raises(ValueError, match="overlap"):
        pressed.run(1e-5)


def cohesive_pour(dt_factor=1.0, seed=2):
    from powderbed.scenarios.generation import place_without_overlap
    rng = np.random.default_rng(seed)
    n = 120
    radii = rng.uniform(6e-6, 12e-6, n)
    lo, hi = np.zeros(3), np.array([0.2e-3, 0.2e-3, 0.3e-3])
    mat = Material(surface_energy=5e-4)
    sim = Simulation(mat, box_lo=lo, box_hi=hi, periodic=(True, True, False), threads=1)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_particles(place_without_overlap(radii, lo, hi, rng), radii)
    sim.dt = sim.dt * dt_factor
    return sim


@pytest.mark.parametrize("gamma", [0.0, 1e-4, 5e-4])
def test_three_times_the_default_time_step_stops_with_the_clear_message(gamma):
    sim = bonded(gamma, on_wall=True, dt_factor=3.0, tangential_speed=1e-4, at_equilibrium=True)
    with pytest.raises(SimulationUnstable, match=r"time step dt = .* too large.*default dt"):
        sim.run(1e-4)
    # the bound (at the deepest overlap the default guard allows, 0.25 R beyond the equilibrium) sits
    # above the default and below what gains energy (3 x, 2.5-fold in 1 ms)
    limit = largest_stable_time_step(sim.material, R12, sim.max_overlap_fraction)
    assert 1.3 * sim.material.default_time_step(R12) < limit < 3 * sim.material.default_time_step(R12)


def test_the_config_default_overlap_guard_is_the_engines():
    from powderbed.config import ScenarioConfig
    from powderbed.engine.simulation import DEFAULT_MAX_OVERLAP_FRACTION
    assert ScenarioConfig().numerics.max_overlap_fraction == DEFAULT_MAX_OVERLAP_FRACTION


def test_a_quasi_static_squeeze_of_a_small_particle_does_not_trip_the_default_guard():
    # a 12 um sphere pressed onto the substrate by 1 uN (here: a strong gravity), as a blade presses
    # bonded particles: with E = 2.3 MPa that is a Hertz overlap of 0.06 R, stable, no instability
    mat = Material(surface_energy=5e-4)
    mass = mat.particle_mass(R12)
    sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(SIDE, SIDE, SIDE), periodic=(True, True, False),
                     gravity=(0, 0, -1e-6 / mass), threads=1)
    sim.add_wall(PlaneWall(z=0.0))
    xi = adhesive_equilibrium_overlap(R12, 5e-4, mat.effective_modulus)
    sim.add_particles([[SIDE / 2, SIDE / 2, R12 - xi]], [R12])
    sim.run(1e-3)
    overlap = R12 - sim.positions[0, 2]
    assert 0.05 * R12 < overlap - xi < 0.25 * R12
    assert sim.kinetic_energy() < 1e-18


def test_a_cohesive_pour_of_small_particles_runs_at_the_default_time_step():
    sim = cohesive_pour(1.0)
    sim.run(0.02)
    assert sim.kinetic_energy() < 1e-12
