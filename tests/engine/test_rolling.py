"""Rolling and twisting resistance (issue 13) against closed forms.

A sphere rolling without slip on the substrate under a saturated rolling torque
mu_r R F_n (F_n = m g) decelerates at a = mu_r g / (1 + I / (m R^2)) = 5/7 mu_r g; the
torques cap at mu_r R* F_n (rolling) and 2/3 mu a F_n (twisting, Marshall); the torques of
a pair are equal and opposite, so the total angular momentum is conserved; the rolling
spring stiffens the stiffest contact mode, and the time-step bound follows it.
"""

import math

import numpy as np
import pytest

from powderbed import Material
from powderbed.engine import PlaneWall, Simulation, SimulationUnstable
from powderbed.engine.laws import (
    TANGENTIAL_MASS_FRACTION,
    WALL_MODE_ROLLING,
    adhesive_equilibrium_overlap,
    hertz_normal_force,
    largest_stable_time_step,
    law_parameters,
    resistance_torque,
)

G = 9.81
R = 20e-6  # m
SIDE = 0.4e-3  # m, periodic box in x and y


def hertz_rest_overlap(mat: Material, r: float) -> float:
    """Overlap (m) of a sphere resting on the substrate: m g = 4/3 E* sqrt(R) xi^1.5."""
    return (mat.particle_mass(r) * G / (4.0 / 3.0 * mat.effective_modulus * math.sqrt(r))) ** (2.0 / 3.0)


def rolling_sphere(mu_r: float, speed: float = 5e-3) -> Simulation:
    mat = Material(rolling_friction=mu_r)
    sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(SIDE, SIDE, SIDE), periodic=(True, True, False), threads=1)
    sim.add_wall(PlaneWall(z=0.0))
    # rolling without slip along +x: v - w_y R = 0 at the contact point
    sim.add_particles([[SIDE / 2, SIDE / 2, R - hertz_rest_overlap(mat, R)]], [R], velocities=[[speed, 0, 0]],
                      angular_velocities=[[0, speed / R, 0]])
    return sim


def speeds(sim: Simulation, duration: float, samples: int = 100):
    times, v, slip = [], [], []

    def record(s):
        times.append(s.time)
        v.append(s.velocities[0, 0])
        slip.append(s.velocities[0, 0] - s.angular_velocities[0, 1] * R)

    sim.run(duration, callback=record, callback_every=max(1, int(round(duration / sim.dt / samples))))
    return np.array(times), np.array(v), np.array(slip)


@pytest.mark.parametrize("mu_r", [0.05, 0.12])
def test_a_sphere_rolling_on_the_substrate_decelerates_at_five_sevenths_mu_r_g(mu_r):
    t, v, slip = speeds(rolling_sphere(mu_r), 3e-3)
    late = t > 0.5e-3  # after the rolling spring has loaded onto its cap (a few steps) and the bounce settled
    slope = np.polyfit(t[late], v[late], 1)[0]
    assert slope == pytest.approx(-5.0 / 7.0 * mu_r * G, rel=0.01)
    # it keeps rolling without slip (the friction needed, 5/7 mu_r m g, is below mu m g)
    assert np.abs(slip[late]).max() < 1e-3 * v[0]


def test_without_rolling_friction_the_sphere_rolls_on():
    t, v, _ = speeds(rolling_sphere(0.0), 3e-3)
    assert abs(np.polyfit(t[t > 0.5e-3], v[t > 0.5e-3], 1)[0]) < 1e-3 * 5.0 / 7.0 * 0.05 * G


def test_the_rolling_torque_caps_at_mu_r_r_star_f_n_and_the_twisting_torque_at_two_thirds_mu_a_f_n():
    mat = Material(rolling_friction=0.3, twisting_resistance=True)
    dt = 1e-7
    prm = law_parameters(mat, dt)
    r_eff, xi = 10e-6, 0.01 * 10e-6
    s = math.sqrt(r_eff * xi)
    f_n = hertz_normal_force(xi, 0.0, s, mat.effective_modulus, mat.normal_dissipation)
    k_t = 8.0 * mat.effective_shear_modulus * s
    eta_t = mat.tangential_dissipation * s  # below the (infinite) cap
    n = np.array([0.0, 0.6, 0.8])

    def torque(w, rolling=(0.0, 0.0, 0.0), phi=0.0, step=dt):
        out = resistance_torque(*n, xi, 0.0, 0.0, 0.0, *w, r_eff, prm, step, *rolling, phi, math.inf)
        return np.array(out[:3]), np.array(out[3:6]), out[6]

    # a fast relative spin perpendicular to n: the torque sits on the cap, opposing the spin
    w = 1e4 * np.array([1.0, 0.0, 0.0])
    m, psi, phi = torque(w)
    assert np.linalg.norm(m) == pytest.approx(0.3 * r_eff * f_n, rel=1e-12)
    assert np.dot(m, w) < 0 and abs(np.dot(m, n)) < 1e-12 * np.linalg.norm(m)
    assert k_t * np.linalg.norm(psi) == pytest.approx(0.3 * f_n, rel=1e-12)  # the spring alone on the cap
    # a slow one: elastic, M = -R* n x (k_t psi + eta_t v_r) with psi = v_r dt, v_r = R* w x n
    w_slow = 1e-3 * np.array([1.0, 0.0, 0.0])
    v_r = r_eff * np.cross(w_slow, n)
    m, psi, _ = torque(w_slow)
    assert np.allclose(psi, v_r * dt, rtol=1e-12, atol=0)
    assert np.allclose(m, r_eff * np.cross(n, -(k_t * v_r * dt + eta_t * v_r)), rtol=1e-12, atol=0)
    # spin about n: twisting, capped at 2/3 mu a F_n with a = sqrt(R* xi)
    m, psi, phi = torque(1e4 * n)
    assert np.allclose(psi, 0.0)
    assert np.dot(m, n) == pytest.approx(-2.0 / 3.0 * mat.friction * s * f_n, rel=1e-12)
    assert np.linalg.norm(np.cross(m, n)) < 1e-12 * np.linalg.norm(m)
    assert 0.5 * k_t * s * s * phi == pytest.approx(2.0 / 3.0 * mat.friction * s * f_n, rel=1e-12)
    # apart: no torque, history cleared
    out = resistance_torque(*n, -1e-9, 0.0, 0.0, 0.0, *w, r_eff, prm, dt, *psi, phi, math.inf)
    assert out == (0.0,) * 7


def angular_momentum(sim: Simulation) -> np.ndarray:
    m = sim.masses
    inertia = 0.4 * m * sim.radii**2
    return (np.cross(sim.positions, m[:, None] * sim.velocities).sum(axis=0)
            + (inertia[:, None] * sim.angular_velocities).sum(axis=0))


@pytest.mark.parametrize("gamma", [0.0, 5e-4], ids=["dry", "cohesive"])
def test_angular_momentum_is_conserved_in_pair_contacts(gamma):
    r1, r2 = 15e-6, 9e-6
    spins = np.random.default_rng(4).normal(0, 300.0, (2, 3))  # rad/s

    def pair(mu_r, twisting):
        mat = Material(surface_energy=gamma, rolling_friction=mu_r, twisting_resistance=twisting)
        sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(SIDE, SIDE, SIDE), periodic=(False, False, False),
                         gravity=(0, 0, 0), threads=1)
        c = np.full(3, SIDE / 2)
        d = np.array([0.3, -0.2, 1.0])
        d /= np.linalg.norm(d)
        xi = 0.005 * r2 + adhesive_equilibrium_overlap(r1 * r2 / (r1 + r2), gamma, mat.effective_modulus)
        sim.add_particles([c, c + d * (r1 + r2 - xi)], [r1, r2], velocities=[d * 1e-4, -d * 1e-4],
                          angular_velocities=spins)
        return sim

    plain = pair(0.0, False)
    resisted = pair(0.4, True)
    l0 = angular_momentum(resisted)
    for _ in range(20):
        plain.step(50)
        resisted.step(50)
        assert np.allclose(angular_momentum(resisted), l0, rtol=0, atol=1e-9 * np.linalg.norm(l0))
    # the resistance acted: the spins differ from the run without it
    assert np.abs(resisted.angular_velocities - plain.angular_velocities).max() > 1.0


def test_the_rolling_spring_stiffens_the_wall_mode_and_the_time_step_bound_follows():
    plain = Material(surface_energy=5e-4)
    rolling = Material(surface_energy=5e-4, rolling_friction=0.1)
    r = 6e-6
    dt_plain = largest_stable_time_step(plain, r, 0.05)
    dt_rolling = largest_stable_time_step(rolling, r, 0.05)
    assert dt_plain / dt_rolling == pytest.approx(math.sqrt(WALL_MODE_ROLLING * TANGENTIAL_MASS_FRACTION), rel=1e-12)
    # the coupled slip + spin mode of a sphere on a wall, from its mass and stiffness matrices
    m, inertia = 1.0, 0.4
    stiffness = np.array([[1.0, -1.0], [-1.0, 2.0]])  # k_t on slip x - R phi, k_t on rolling R phi (R = 1)
    omega2 = np.linalg.eigvals(np.linalg.solve(np.diag([m, inertia]), stiffness)).real.max()
    assert omega2 == pytest.approx(WALL_MODE_ROLLING, rel=1e-12)
    assert rolling.default_time_step(r) < 0.8 * dt_rolling  # the default dt keeps a margin


def bonded_sphere_on_wall(dt: float, mu_r: float = 0.3) -> Simulation:
    r = 6e-6
    mat = Material(surface_energy=5e-4, rolling_friction=mu_r, twisting_resistance=True)
    sim = Simulation(mat, box_lo=(0, 0, 0), box_hi=(2e-4, 2e-4, 2e-4), periodic=(True, True, False),
                     gravity=(0, 0, 0), threads=1, dt=dt)
    sim.add_wall(PlaneWall(z=0.0))
    xi = adhesive_equilibrium_overlap(r, 5e-4, mat.effective_modulus)
    sim.add_particles([[1e-4, 1e-4, r - xi]], [r], velocities=[[1e-4, 0, 0]], angular_velocities=[[0, 0, 50.0]])
    return sim


def test_a_bonded_small_sphere_with_rolling_resistance_settles_at_the_largest_stable_time_step():
    probe = bonded_sphere_on_wall(1e-9)
    limit = largest_stable_time_step(probe.material, 6e-6, probe.max_overlap_fraction)
    sim = bonded_sphere_on_wall(0.97 * limit)
    energies = [sim.kinetic_energy()]
    sim.run(2e-3, callback=lambda s: energies.append(s.kinetic_energy()), callback_every=20)
    energies = np.array(energies)
    assert energies.max() < 1.01 * energies[0]  # no energy comes in
    # the kinetic energy swings with the springs' elastic energy, but every swing is smaller
    q = len(energies) // 4
    assert energies[3 * q:].max() < 1e-3 * energies[q:2 * q].max()
    assert energies[-1] < 1e-6 * energies[0]  # rolling and twisting resistance stop the sphere
    # a dt the tangential mode alone would allow is refused with rolling resistance
    too_large = bonded_sphere_on_wall(1.1 * limit)
    with pytest.raises(SimulationUnstable, match="too large"):
        too_large.step(1)
