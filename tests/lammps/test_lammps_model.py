"""The SPEC 2.1-2.4 contact model mapped onto LAMMPS pair_style granular (powderbed.lammps.model), measured in LAMMPS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from powderbed import Material
from powderbed.lammps import LammpsNotAvailable
from powderbed.lammps.model import (damping_parameter, granular_model, jkr_pulloff_distance, radius_classes,
                                    reduced_mass, required_packages, restitution_sensitivity)
from powderbed.lammps.probe import CENTRE, force, head_on, run_probe
from powderbed.lammps.runtime import require_packages

MATERIAL = Material()
COHESIVE = MATERIAL.with_surface_energy(1e-4)
R50 = 18.5e-6  # the median particle (m)
#: classes of the default PSD (6-39.5 um) at a coarse tolerance, so that the decks stay small
TOLERANCE = 0.06
CLASSES = radius_classes(MATERIAL, 6e-6, 39.5e-6, tolerance=TOLERANCE)


def restitution_of_law(r1: float, r2: float | None, speed: float, material: Material = MATERIAL) -> float:
    """Normal restitution of SPEC 2.1, m_eff xi'' = -rho_H xi^1.5 - 2 A_n E* sqrt(R* xi) xi' (force >= 0), integrated."""
    r_eff = r1 if r2 is None else r1 * r2 / (r1 + r2)
    m_eff = reduced_mass(material, r1, r2)
    rho_h = 4.0 / 3.0 * material.effective_modulus * math.sqrt(r_eff)
    c = 2.0 * material.normal_dissipation * material.effective_modulus

    def rhs(_t, y):
        xi, rate = y
        if xi <= 0:
            return [rate, 0.0]
        return [rate, -max(0.0, rho_h * xi**1.5 + c * math.sqrt(r_eff * xi) * rate) / m_eff]

    def separated(_t, y):
        return y[0]
    separated.terminal, separated.direction = True, -1
    t_c = material.hertz_contact_time(r1, r2 or 0.0, speed)
    sol = solve_ivp(rhs, [0, 20 * t_c], [1e-18, speed], events=separated, rtol=1e-10, atol=1e-20,
                    max_step=t_c / 200)
    return -sol.y_events[0][0][1] / speed


def lammps_restitution(r1: float, r2: float | None, speed: float, classes=CLASSES) -> float:
    """Head-on impact at `speed` in LAMMPS (dt = t_c / 2000); r2 None: onto the floor."""
    t_c = MATERIAL.hertz_contact_time(r1, r2 or 0.0, speed)
    rows = head_on(MATERIAL, classes, r1, r2, speed, dt=t_c / 2000, duration=2 * t_c, gap=1e-12, every=4000)
    return rows[-1, 2] / speed


def test_classes_cover_the_psd_and_get_finer_where_restitution_is_sensitive():
    """Each class spans ln(hi/lo) = tolerance / (1.5 S): the smallest, most damped, are the narrowest."""
    edges = np.array(CLASSES.edges)
    assert edges[0] == 6e-6 and edges[-1] >= 39.5e-6 and np.all(np.diff(edges) > 0)
    widths = np.diff(np.log(edges))[:-1]
    assert np.all(np.diff(widths) > 0)
    x = damping_parameter(MATERIAL, 3e-6, reduced_mass(MATERIAL, 6e-6, 6e-6), 0.1)
    assert widths[0] == pytest.approx(TOLERANCE / (1.5 * restitution_sensitivity(x)), rel=1e-9)
    assert CLASSES.type_of(np.array([6e-6, 39.5e-6])).tolist() == [1, CLASSES.n]


def test_restitution_sensitivity_matches_finite_difference_of_the_law():
    """S = -d ln e / d ln(damping) of the tabulated dimensionless law equals that of the dimensional ODE."""
    r, v = 6e-6, 0.01
    e0 = restitution_of_law(r, r, v)
    e1 = restitution_of_law(r, r, v, Material(normal_dissipation=1.01 * MATERIAL.normal_dissipation))
    x = damping_parameter(MATERIAL, r / 2, reduced_mass(MATERIAL, r, r), v)
    assert -math.log(e1 / e0) / math.log(1.01) == pytest.approx(restitution_sensitivity(x), rel=0.02)


@pytest.mark.parametrize("speed", [0.01, 0.1])
@pytest.mark.parametrize("pair", ["small-edge-low", "small-edge-high", "median", "small+large"])
def test_pair_restitution_is_spec_law_within_the_class_tolerance(pair, speed):
    """Pairs at the edges of their classes (the worst case) bounce as SPEC 2.1's law within the tolerance."""
    lo, hi = CLASSES.bounds(1)
    r1, r2 = {"small-edge-low": (lo, lo), "small-edge-high": (hi * (1 - 1e-9), hi * (1 - 1e-9)),
              "median": (R50, R50), "small+large": (lo, 39.5e-6)}[pair]
    expected = restitution_of_law(r1, r2, speed)
    assert lammps_restitution(r1, r2, speed) == pytest.approx(expected, rel=TOLERANCE + 0.005)


def test_one_class_for_all_sizes_damps_a_small_pair_far_too_little():
    """With a single type (the old mapping) LAMMPS's eta_0 m_eff a damping lets a 12 um pair bounce far above SPEC."""
    one = radius_classes(MATERIAL, 6e-6, 39.5e-6, tolerance=math.inf)
    assert one.n == 1
    assert lammps_restitution(6e-6, 6e-6, 0.01, classes=one) > restitution_of_law(6e-6, 6e-6, 0.01) + 0.2


@pytest.mark.parametrize("radius", [6e-6, R50])
def test_wall_restitution_within_its_group_error(radius):
    """A sphere on the floor bounces as SPEC 2.1's wall law within its wall group's error bound, 1.5 S ln(hi/lo)."""
    kind = int(CLASSES.type_of(np.array([radius]))[0])
    first, last = next(group for group in CLASSES.wall_groups if group[0] <= kind <= group[1])
    lo, hi = CLASSES.bounds(first)[0], CLASSES.bounds(last)[1]
    x = damping_parameter(MATERIAL, lo, reduced_mass(MATERIAL, lo, None), 0.1)
    bound = 1.5 * restitution_sensitivity(x) * math.log(hi / lo)
    assert lammps_restitution(radius, None, 0.1) == pytest.approx(restitution_of_law(radius, None, 0.1),
                                                                  rel=bound + 0.005)


def test_damping_of_a_class_pair_brackets_spec_for_its_pairs():
    """eta_0(k, l) m_eff(R_i, R_j) = 2 A_n E* times a factor within exp(+-3h) for R_i, R_j in the classes."""
    two_an_estar = 2.0 * MATERIAL.normal_dissipation * MATERIAL.effective_modulus
    k, l = 3, 10
    (lo_k, hi_k), (lo_l, hi_l) = CLASSES.bounds(k), CLASSES.bounds(l)
    eta0 = CLASSES.pair_damping(MATERIAL, k, l)
    low, high = eta0 * reduced_mass(MATERIAL, lo_k, lo_l), eta0 * reduced_mass(MATERIAL, hi_k, hi_l)
    assert low < two_an_estar < high
    assert low * high == pytest.approx(two_an_estar**2, rel=1e-12)


def test_cohesive_model_uses_jkr_with_spec_surface_energy():
    """With gamma > 0 the normal model is jkr E eta_0 nu gamma, and limit_damping is left out."""
    fields = granular_model(COHESIVE, 1e11).split()
    assert fields[0] == "jkr"
    assert float(fields[4]) == pytest.approx(1e-4)
    assert "limit_damping" not in fields


@pytest.mark.parametrize("gap", [1e-9, 1e-8, 3e-7, 0.99e-6])
@pytest.mark.parametrize("radii", [(R50, R50), (6e-6, 39.5e-6), (6.01e-6, 6.02e-6)], ids=["median", "across", "within"])
def test_van_der_waals_between_spheres_is_spec_without_binning(radii, gap):
    """lepton/sphere uses the two actual radii: A_H R*/(6 (gap + D_min)^2) to round-off up to D_max."""
    r1, r2 = radii
    r_eff = r1 * r2 / (r1 + r2)
    expected = COHESIVE.hamaker_constant * r_eff / (6 * (gap + COHESIVE.vdw_min_distance) ** 2)
    assert force(COHESIVE, CLASSES, r1, r2, gap) == pytest.approx(expected, rel=1e-6)


def test_van_der_waals_tail_beyond_d_max_is_negligible_and_ends_at_the_block_cutoff():
    """Beyond D_max the tail runs on to the type-block cutoff, below 1e-7 of the contact force, then stops."""
    r = 6e-6
    contact = COHESIVE.hamaker_constant * r / 2 / (6 * COHESIVE.vdw_min_distance**2)
    assert 0 <= force(COHESIVE, CLASSES, r, r, 1.01e-6) < 1e-7 * contact
    first, last = CLASSES.wall_groups[0]
    beyond = CLASSES.pair_cutoff(COHESIVE, last, last) - 2 * r + 1e-8
    assert force(COHESIVE, CLASSES, r, r, beyond) == 0.0


@pytest.mark.parametrize("gap", [-5e-9, 1e-8, 3e-7])
def test_a_cohesionless_phase_of_a_cohesive_deck_is_hertz_without_van_der_waals(gap):
    """preparation.cohesionless_deposition: the overlay stays (pair_style is issued once) with a cutoff of 0,
    so across a gap there is no force and in contact the Hertz force of the cohesionless material."""
    positions = [CENTRE, CENTRE + [2 * R50 + gap, 0.0, 0.0]]

    def fx(material, cohesive):
        rows = run_probe(material, CLASSES, [R50, R50], positions, np.zeros((2, 3)), ["fx[1]"], 1e-12, 0,
                         cohesive=cohesive)
        return float(rows[-1, 1])

    assert fx(COHESIVE, cohesive=False) == fx(MATERIAL, cohesive=False)
    if gap > 0:
        assert fx(COHESIVE, cohesive=False) == 0.0 and fx(COHESIVE, cohesive=True) > 0.0
    else:
        assert fx(COHESIVE, cohesive=False) < 0.0  # repelled: pushed towards -x


@pytest.mark.parametrize("wall", ["floor", "blade"])
@pytest.mark.parametrize("gap", [1e-9, 3e-7, 1.01e-6])
def test_van_der_waals_of_the_walls_is_spec_with_r_eff_equal_radius(wall, gap):
    """fix addforce with atom-style variables: A_H R/(6 (gap + D_min)^2) from the floor and from the blade's face."""
    r = 10e-6
    expected = COHESIVE.hamaker_constant * r / (6 * (gap + COHESIVE.vdw_min_distance) ** 2) if gap <= 1e-6 else 0
    assert force(COHESIVE, CLASSES, r, None, gap, wall=wall) == pytest.approx(expected, rel=1e-6, abs=1e-30)


def test_van_der_waals_in_contact_adds_4_pi_gamma_r_eff_to_lammps_jkr():
    """Overlapping spheres: the force is LAMMPS's JKR, (4/3) E* a^3/R* - 4 sqrt(pi a^3 gamma E*), minus
    the overlay's A_H R*/(6 D_min^2) = 4 pi gamma R*."""
    xi, r_eff, e_star, gamma = 2e-8, R50 / 2, MATERIAL.effective_modulus, 1e-4
    a = brentq(lambda a: a * a / r_eff - math.sqrt(4 * math.pi * a * gamma / e_star) - xi, 1e-9, 1e-5, xtol=1e-20)
    jkr = 4 / 3 * e_star * a**3 / r_eff - 4 * math.sqrt(math.pi * a**3 * gamma * e_star)
    assert -force(COHESIVE, CLASSES, R50, R50, -xi) == pytest.approx(jkr - 4 * math.pi * gamma * r_eff, rel=1e-6)


def test_jkr_neck_breaks_at_lammps_pulloff_distance_half_of_spec():
    """Two median spheres pulled apart: LAMMPS's jkr neck breaks at (3 pi^2 gamma^2 R*/(16 E*^2))^(1/3).

    That is 3^(-2/3) = 0.48 of SPEC 2.3's xi_t, a documented model difference; the force then
    falls to the van der Waals attraction alone.
    """
    speed = 0.01
    positions = [[1e-4, 1e-4, 1e-4], [1e-4 + 2 * R50 - 1e-9, 1e-4, 1e-4]]
    rows = run_probe(COHESIVE, CLASSES, [R50, R50], positions, [[-speed / 2, 0, 0], [speed / 2, 0, 0]],
                     [f"x[2]-x[1]-{2 * R50!r}", "fx[2]"], 5e-10, 3000, every=2)
    gap, pull = rows[:, 1], -rows[:, 2]
    broken = np.flatnonzero(pull[1:] < 0.5 * pull[:-1])[0]
    r_eff = R50 / 2
    a0 = (9 * math.pi * 1e-4 * r_eff**2 / MATERIAL.effective_modulus) ** (1 / 3)
    spec_xi_t = 0.5 * 6 ** (-1 / 3) * a0**2 / r_eff
    assert gap[broken] == pytest.approx(jkr_pulloff_distance(COHESIVE, r_eff), rel=0.02)
    assert jkr_pulloff_distance(COHESIVE, r_eff) == pytest.approx(3 ** (-2 / 3) * spec_xi_t, rel=1e-12)
    vdw = COHESIVE.hamaker_constant * r_eff / (6 * (gap[broken + 1] + COHESIVE.vdw_min_distance) ** 2)
    assert pull[broken + 1] == pytest.approx(vdw, rel=1e-3)


def test_a_missing_lammps_package_is_named_before_the_run():
    """require_packages names what the executable lacks and how to get it; the wheel has GRANULAR and LEPTON."""
    require_packages(required_packages(COHESIVE))
    with pytest.raises(LammpsNotAvailable, match="lacks the package\\(s\\) NOSUCH .* -D PKG_NOSUCH=on"):
        require_packages(["GRANULAR", "NOSUCH"])


def _load_bench_peer():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "bench" / "peer_lammps.py"
    spec = importlib.util.spec_from_file_location("peer_lammps", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bed_peer_counts_four_contacts_in_a_square_lattice():
    """Equal spheres on a periodic square lattice, each pressed on 4 neighbours: 4 contacts per particle."""
    peer = _load_bench_peer()
    spacing = 2 * R50 * (1 - 1e-3)
    i, j = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
    positions = np.column_stack([(i.ravel() + 0.5) * spacing, (j.ravel() + 0.5) * spacing,
                                 np.full(16, R50 * (1 - 1e-3))])
    result = peer.run_lammps_bed(positions, np.full(16, R50), (0, 0, 0), (4 * spacing, 4 * spacing, 4 * R50),
                                 MATERIAL, dt=1e-8, steps=10, cohesive=False, ranks=1)
    assert result["contacts_per_particle"] == pytest.approx(4.0)
    assert result["n"] == 16 and result["steps"] == 10 and result["engine"] == "lammps"
    assert result["particle_steps_per_s"] == pytest.approx(16 * 10 / result["wall_s"])
