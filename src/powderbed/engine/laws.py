"""Contact force laws of SPEC.md section 2: the one physics source of the engine.

Every function is a small pure ``@njit`` function on scalars, so the pair loop, the wall
loop (and a future GPU backend) all call the same code. SI units throughout.

Conventions: overlap ``xi = R_i + R_j - |r_i - r_j|`` (m, > 0 in contact), unit normal
``n`` from j to i, forces act on i (j gets the opposite).

The material enters through a flat float64 parameter vector built by
:func:`law_parameters`; the ``P_*`` constants index it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from powderbed.materials import Material

# indices into the parameter vector
P_E_STAR = 0  # effective modulus E* (Pa)
P_G_STAR = 1  # effective shear modulus G* (Pa)
P_A_N = 2  # normal dissipative parameter A_n (s)
P_A_T = 3  # tangential dissipative parameter A_t = 2 A_n E* (Pa s)
P_MU = 4  # sliding friction coefficient (-)
P_GAMMA = 5  # surface energy gamma (J/m^2)
P_D_MIN = 6  # van der Waals cut-off distance D_min (m)
P_D_MAX = 7  # van der Waals maximum distance D_max (m)
P_HAMAKER = 8  # Hamaker constant A_H (J)
P_JKR_C = 9  # c = sqrt(4 pi gamma / E*) of the JKR relation (m^0.5)
P_JKR_FORCE = 10  # 4 sqrt(pi gamma E*): F_JKR = P_JKR_FORCE a^1.5 (N / m^1.5)
P_VDW_CONTACT = 11  # A_H / (6 D_min^2): the van der Waals force in contact per R* (N/m)
P_DAMPING_CAP = 12  # kappa_n rho 4/3 pi / dt: the normal dashpot cap is this x R_i^3 R_j^3 / (R_i^3 + R_j^3) (kg/(m^3 s))
P_TANGENTIAL_CAP = 13  # the tangential dashpot cap / the normal one: 2/7 kappa_t / kappa_n (-)
P_XI_EQ = 14  # xi_eq / R*^(1/3): the adhesive equilibrium overlap is this x R*^(1/3) (m^(2/3)); 0 without cohesion
P_OVERLAP_LIMIT = 15  # the overlap guard's fraction of the radius (read where the guard is evaluated)
P_MU_ROLL = 16  # coefficient of rolling resistance mu_r (-); 0: no rolling torque
P_TWIST = 17  # 1 with twisting resistance, else 0
N_PARAMETERS = 18

#: rows of a contact's spring history: the tangential spring (m) in rows 0-2; with rolling or
#: twisting resistance also the rolling displacement (m) in rows 3-5 and the twist angle (rad)
#: in row 6. Without them the arrays keep their three rows (same layout and data as before).
SPRING_ROWS = 3
RESISTANCE_SPRING_ROWS = 7

#: The largest damping rates c dt / m_c the dashpots get (kappa_n, kappa_t of ``damping_cap``).
#: An explicit step damps a contact stably only while c dt / m_c stays below about 1; the
#: Hertz and Mindlin dashpots of the smallest particles exceed that at the default dt (c ~ R^1.5,
#: m ~ R^3), so there the coefficients are capped at kappa m_c / dt (docs/engine.md). The
#: normal cap (0.8) binds only on bonded 12-16 um particles (a free 12 um pair meeting at
#: 100 mm/s reaches 0.77); the tangential one (0.35, with the spin in m_c) on 12-24 um ones.
NORMAL_DAMPING_RATE_LIMIT = 0.8
TANGENTIAL_DAMPING_RATE_LIMIT = 0.35
#: effective mass of the tangential (sliding + rolling) motion of two solid spheres that can
#: spin, as a fraction of m_eff: 1 / m_t = (1 + R^2 m / I)(1/m_i + 1/m_j) = 3.5 / m_eff
TANGENTIAL_MASS_FRACTION = 2.0 / 7.0

# contact-history flag bits
FLAG_TOUCH = 1  # the pair overlapped at the last evaluation (tangential spring valid)
FLAG_NECK = 2  # a JKR adhesive neck exists

JKR_MAX_ITERATIONS = 80
#: Newton stops when a step is below this fraction of a; convergence is quadratic, so the
#: remaining error is far smaller (and at most this size at the pull-off fold, where it is linear)
JKR_RELATIVE_TOLERANCE = 1e-7
#: the same in s = sqrt(a), the variable Newton's method iterates (a relative change of s is half that of a)
JKR_S_TOLERANCE = 0.5 * JKR_RELATIVE_TOLERANCE
SIX_POW_MINUS_THIRD = 6.0 ** (-1.0 / 3.0)
#: Zero-load equilibrium of SPEC 2.1 + 2.3 + 2.4 (Hertz against JKR plus the in-contact van der
#: Waals force 4 pi gamma R*) in the units a_0 (contact radius) and a_0^2 / R* (overlap), where
#: the laws are universal: xi~ = a~^2 - 2/3 sqrt(a~), 4/3 xi~^1.5 = 4/3 a~^1.5 + 4/9.
ADHESIVE_EQUILIBRIUM_RADIUS = 1.6270439011852555
ADHESIVE_EQUILIBRIUM_OVERLAP = 1.7969009827360534


def law_parameters(material: Material, dt: float | None = None, overlap_limit: float = math.inf) -> tuple:
    """The contact laws' parameters for ``material``: a tuple of N_PARAMETERS floats (indices ``P_*``).

    ``dt`` (s) sets the dashpot cap (``P_DAMPING_CAP``); None leaves the dashpots uncapped.
    ``overlap_limit``: the overlap guard's fraction of the smaller radius.

    A tuple, not an array: numba passes it by value, so the kernels hold the parameters in
    registers and never load them from memory. Loads from an array inside the laws' branches
    became masked gathers in the vectorised pair loops, and on CPUs whose LLVM cost model has no
    fast gathers (AMD Zen 2 and 3) that left those loops scalar (docs/engine.md, "Keeping the pair
    loop vectorised").
    """
    p = np.zeros(N_PARAMETERS)
    p[P_E_STAR] = material.effective_modulus
    p[P_G_STAR] = material.effective_shear_modulus
    p[P_A_N] = material.normal_dissipation
    p[P_A_T] = material.tangential_dissipation
    p[P_MU] = material.friction
    p[P_GAMMA] = material.surface_energy
    p[P_D_MIN] = material.vdw_min_distance
    p[P_D_MAX] = material.vdw_max_distance
    p[P_HAMAKER] = material.hamaker_constant
    gamma, e_star = material.surface_energy, material.effective_modulus
    p[P_JKR_C] = math.sqrt(4.0 * math.pi * gamma / e_star)
    p[P_JKR_FORCE] = 4.0 * math.sqrt(math.pi * gamma * e_star)
    p[P_VDW_CONTACT] = material.hamaker_constant / (6.0 * material.vdw_min_distance**2)
    p[P_DAMPING_CAP] = (NORMAL_DAMPING_RATE_LIMIT * material.density * 4.0 / 3.0 * math.pi / dt) if dt else math.inf
    kappa_n, kappa_t = NORMAL_DAMPING_RATE_LIMIT, TANGENTIAL_DAMPING_RATE_LIMIT
    p[P_TANGENTIAL_CAP] = TANGENTIAL_MASS_FRACTION * (kappa_t / kappa_n if math.isfinite(kappa_n) else 1.0)
    p[P_XI_EQ] = ADHESIVE_EQUILIBRIUM_OVERLAP * (9.0 * math.pi * gamma / e_star) ** (2.0 / 3.0)
    p[P_OVERLAP_LIMIT] = overlap_limit
    p[P_MU_ROLL] = material.rolling_friction
    p[P_TWIST] = 1.0 if material.twisting_resistance else 0.0
    return tuple(float(v) for v in p)


def spring_rows(material: Material) -> int:
    """Rows of the contact spring history for ``material`` (SPRING_ROWS or RESISTANCE_SPRING_ROWS)."""
    return RESISTANCE_SPRING_ROWS if material.contact_resistance else SPRING_ROWS


def adhesive_equilibrium_overlap(r_eff: float, gamma: float, e_star: float) -> float:
    """Overlap (m) at which a resting cohesive contact carries no load, SPEC 2.1 + 2.3 + 2.4:
    ADHESIVE_EQUILIBRIUM_OVERLAP x a_0^2 / R* (0 without cohesion). E.g. 2.0 % of the radius
    for two 12 um particles at gamma = 0.5 mJ/m^2, 2.6 % for one on a wall."""
    if gamma <= 0:
        return 0.0
    a0 = (9.0 * math.pi * gamma * r_eff * r_eff / e_star) ** (1.0 / 3.0)
    return ADHESIVE_EQUILIBRIUM_OVERLAP * a0 * a0 / r_eff


#: dt x the angular frequency of the stiffest contact mode may not exceed this (measured: a
#: bonded 12 um sphere on a wall settles at 0.97 and gains energy at 1.16, with the capped dashpot)
STABLE_OMEGA_DT = 1.0
#: omega^2 of the stiffest mode of a sphere on a wall, in units of k_t / m. Mindlin spring alone:
#: 1 / (2/7) = 3.5. With the rolling spring (k_r = k_t on the rolling displacement R w, i.e. a
#: torque stiffness k_t R^2) the two springs couple slip and spin: with y = R phi the stiffness
#: matrix is k_t [[1, -1], [-1, 2]] on the masses diag(m, 2/5 m), whose largest eigenvalue is
#: (3 + sqrt(13/2)) k_t / m = 5.55 k_t / m (dt 1.26 x smaller). Twisting adds a spin about the
#: normal, decoupled from both and far softer (0.5 k_t a^2 on 2/5 m R^2, a^2 = R xi).
WALL_MODE_TANGENTIAL = 1.0 / TANGENTIAL_MASS_FRACTION
WALL_MODE_ROLLING = 3.0 + math.sqrt(6.5)


def largest_stable_time_step(material: Material, r_min: float, max_overlap_fraction: float) -> float:
    """Largest dt (s) for which every contact of the smallest particle (radius ``r_min``, m)
    integrates stably, dashpots capped: STABLE_OMEGA_DT / omega of its stiffest mode, the
    Mindlin spring on a wall (R* = R, tangential mass 2/7 m) at the deepest overlap the guard
    allows, the adhesive equilibrium plus ``max_overlap_fraction`` x R. With the default guard
    (0.25) about 1.45 x the default dt (0.2 t_R) for the SPEC material at any gamma (2 x with a
    0.05 guard); with rolling resistance the rolling spring stiffens that mode
    (``WALL_MODE_ROLLING``): about 1.15 x the default dt."""
    xi = adhesive_equilibrium_overlap(r_min, material.surface_energy, material.effective_modulus)
    xi += max_overlap_fraction * r_min
    k_t = 8.0 * material.effective_shear_modulus * math.sqrt(r_min * xi)
    mode = WALL_MODE_ROLLING if material.rolling_friction > 0 else WALL_MODE_TANGENTIAL
    return STABLE_OMEGA_DT / math.sqrt(mode * k_t / material.particle_mass(r_min))


def adhesion_energy_bound(r_eff, gamma: float, e_star: float, d_min: float):
    """Upper bound (J) of the energy one cohesive contact can release as it forms, SPEC 2.3 + 2.4:
    the largest attraction (at the equilibrium, 3.21 x 9 pi gamma R*) times the equilibrium
    overlap, plus the van der Waals work from D_max to contact, 4 pi gamma R* D_min. Works on
    arrays of ``r_eff`` (m) too."""
    r_eff = np.asarray(r_eff, dtype=np.float64)
    if gamma <= 0:
        return np.zeros_like(r_eff)
    a0 = np.cbrt(9.0 * math.pi * gamma * r_eff * r_eff / e_star)
    f0 = 9.0 * math.pi * gamma * r_eff
    attraction = (4.0 / 3.0 * ADHESIVE_EQUILIBRIUM_RADIUS**1.5 + 4.0 / 9.0) * f0
    return attraction * ADHESIVE_EQUILIBRIUM_OVERLAP * a0 * a0 / r_eff + 4.0 * math.pi * gamma * r_eff * d_min


@njit(cache=True, inline="always")
def overlap_beyond_equilibrium(xi, r_eff, prm):
    """Overlap beyond the adhesive equilibrium of the pair (m): what the overlap guard measures."""
    return xi - prm[P_XI_EQ] * np.cbrt(r_eff)


@njit(cache=True, inline="always")
def damping_cap(prm, r_i3, r_j3):
    """Largest normal dashpot coefficient (kg/s) of a pair with radii cubed ``r_i3``, ``r_j3``
    (m^3): kappa_n m_eff / dt with m_eff = rho 4/3 pi R_i^3 R_j^3 / (R_i^3 + R_j^3)."""
    return prm[P_DAMPING_CAP] * (r_i3 * r_j3 / (r_i3 + r_j3))


@njit(cache=True, inline="always")
def wall_damping_cap(prm, r_i3):
    """``damping_cap`` of a particle on a wall (m_eff = m_i) (kg/s)."""
    return prm[P_DAMPING_CAP] * r_i3


@njit(cache=True, inline="always")
def hertz_normal_force(xi, xi_dot, sqrt_r_xi, e_star, a_n, cap=math.inf):
    """Hertz visco-elastic normal force magnitude (N), SPEC 2.1; never attractive.

    F = max(0, rho_H xi^1.5 + 1.5 A_n rho_H sqrt(xi) xi_dot), rho_H = 4/3 E* sqrt(R*),
    written as 4/3 E* sqrt(R* xi) xi + eta_n xi_dot with the dashpot coefficient
    eta_n = 2 A_n E* sqrt(R* xi) (kg/s), capped at ``cap`` (see ``damping_cap``). ``xi`` > 0
    overlap (m), ``xi_dot`` its rate (m/s), ``sqrt_r_xi`` = sqrt(R* xi) (m), shared with the
    tangential law.
    """
    eta = 2.0 * a_n * e_star * sqrt_r_xi
    eta = eta if eta < cap else cap
    f = 4.0 / 3.0 * e_star * sqrt_r_xi * xi + eta * xi_dot
    return f if f > 0.0 else 0.0


@njit(cache=True)
def jkr_zero_load_radius(r_eff, gamma, e_star):
    """Zero-load JKR contact radius a_0 = (9 pi gamma R*^2 / E*)^(1/3) (m), SPEC 2.3."""
    return np.cbrt(9.0 * math.pi * gamma * r_eff * r_eff / e_star)


@njit(cache=True)
def jkr_pull_off_overlap(r_eff, gamma, e_star):
    """Displacement-controlled pull-off distance xi_t = 1/2 6^(-1/3) a_0^2 / R* (m), SPEC 2.3.

    The neck breaks when the overlap falls below -xi_t.
    """
    a0 = jkr_zero_load_radius(r_eff, gamma, e_star)
    return 0.5 * SIX_POW_MINUS_THIRD * a0 * a0 / r_eff


@njit(cache=True, inline="always")
def _neck_breaks(xi, r_eff, c):
    # xi < -xi_t with xi_t^3 = (81/768) c^4 R*: no cube root needed
    if xi >= 0.0:
        return False
    c2 = c * c
    return -xi * xi * xi > 81.0 / 768.0 * c2 * c2 * r_eff


@njit(cache=True)
def jkr_neck_breaks(xi, r_eff, gamma, e_star):
    """True when xi < -xi_t (the neck breaks), SPEC 2.3."""
    return _neck_breaks(xi, r_eff, math.sqrt(4.0 * math.pi * gamma / e_star))


@njit(cache=True, inline="always")
def _jkr_newton_step(s, cr, xr):
    """One Newton step for s = sqrt(a) on the JKR relation multiplied through by R*:
    g(s) = s^4 - c R* s - xi R* = 0 (``cr`` = c R*, ``xr`` = xi R*). Returns (s^3, step): no square
    root and one division, where a Newton step in a needs two of each. g is convex for s > 0 and
    increasing above the fold (s^3 > c R*/4), so from above the root the iterates fall monotonically."""
    s3 = s * s * s
    return s3, (s3 * s - (cr * s + xr)) / (4.0 * s3 - cr)


@njit(cache=True, inline="always")
def _jkr_radius(xi, r_eff, c, a_guess):
    """(a, sqrt(a)) of the stable JKR branch; see ``jkr_contact_radius``. Newton's method in
    s = sqrt(a) (``_jkr_newton_step``), stopped when a step is below half of JKR_RELATIVE_TOLERANCE
    of s (the tolerance in a)."""
    fold = 0.25 * c * r_eff  # a_c^1.5 = s_c^3, where the slope of the relation vanishes
    if a_guess > 0.0:
        s = math.sqrt(a_guess)
    else:
        a0 = np.cbrt(2.25 * c * c * r_eff * r_eff)  # a_0^3 = 9 pi gamma R*^2 / E* = 9/4 c^2 R*^2
        s = math.sqrt(a0 + math.sqrt(r_eff * max(xi, 0.0)))
    cr = c * r_eff
    xr = xi * r_eff
    for _ in range(JKR_MAX_ITERATIONS):
        s3, step = _jkr_newton_step(s, cr, xr)
        if s3 <= fold:  # at/below the fold: the pull-off point itself
            a_c = np.cbrt(fold * fold)
            return a_c, math.sqrt(a_c)
        s_next = s - step
        if math.fabs(step) <= JKR_S_TOLERANCE * s:
            return s_next * s_next, s_next
        s = s_next
    return s * s, s


@njit(cache=True, inline="always")
def _jkr_radius_two_steps(xi, r_eff, c, a_guess):
    """``_jkr_radius`` as two Newton steps from ``a_guess`` without a loop or an early return, for
    the vectorised cohesive pair loop: (a, sqrt(a), ok). Where ``_jkr_radius`` converges within these
    two steps (the usual case from the previous step's radius) the result is its result to the last
    bit (the same arithmetic, chosen arithmetically); ok is 0 elsewhere (a new neck, the fold, a
    slower convergence), and the pair is then evaluated by ``_jkr_radius`` itself."""
    fold = 0.25 * c * r_eff
    cr = c * r_eff
    xr = xi * r_eff
    s0 = math.sqrt(a_guess)
    s0_3, step1 = _jkr_newton_step(s0, cr, xr)
    s1 = s0 - step1
    done1 = math.fabs(step1) <= JKR_S_TOLERANCE * s0
    s1_3, step2 = _jkr_newton_step(s1, cr, xr)
    s2 = s1 - step2
    done2 = math.fabs(step2) <= JKR_S_TOLERANCE * s1
    # bitwise, not short-circuit: no branches, so that the loop calling this vectorises
    ok = (a_guess > 0.0) & (s0_3 > fold) & (done1 | ((s1_3 > fold) & done2))
    # the converged step's result, chosen arithmetically (a conditional expression here keeps the
    # calling loop from vectorising): w x + (1 - w) y is x or y exactly for w = 1 or 0 (y, x finite)
    w = 1.0 * done1
    s = w * s1 + (1.0 - w) * s2
    ok = ok & (s - s == 0.0)  # and finite (an unused branch can be inf)
    return s * s, s, 1.0 * ok


@njit(cache=True)
def jkr_contact_radius(xi, r_eff, gamma, e_star, a_guess):
    """Contact radius a (m) on the stable JKR branch for overlap ``xi`` (m), SPEC 2.3.

    Solves xi = a^2/R* - c sqrt(a), c = sqrt(4 pi gamma / E*), for a >= a_c = a_0 6^(-2/3)
    (where the slope vanishes: a_c^1.5 = c R*/4) by Newton's method from ``a_guess`` (the
    previous step's value; 0 for a new neck). On the stable branch the residual is
    increasing and convex, so Newton converges monotonically after its first step; a new
    neck starts from a_0 + sqrt(R* max(xi, 0)), above the root. Valid for xi >= -xi_t; at
    xi = -xi_t it returns a_c. From the previous step's value one iteration usually suffices.
    """
    return _jkr_radius(xi, r_eff, math.sqrt(4.0 * math.pi * gamma / e_star), a_guess)[0]


@njit(cache=True)
def jkr_adhesive_force(a, gamma, e_star):
    """JKR adhesive force magnitude F = 4 sqrt(pi a^3 gamma E*) (N), attractive, SPEC 2.3."""
    return 4.0 * math.sqrt(math.pi * a * a * a * gamma * e_star)


@njit(cache=True, inline="always")
def vdw_force(xi, r_eff, hamaker, d_min, d_max):
    """Van der Waals attraction magnitude (N), SPEC 2.4.

    A_H R* / (6 D_min^2) in contact (xi > 0), A_H R* / (6 (xi - D_min)^2) for
    -D_max <= xi <= 0, zero for larger gaps.
    """
    if xi > 0.0:
        return hamaker * r_eff / (6.0 * d_min * d_min)
    if xi >= -d_max:
        gap = xi - d_min
        return hamaker * r_eff / (6.0 * gap * gap)
    return 0.0


@njit(cache=True, inline="always")
def contact_force(nx, ny, nz, xi, vx, vy, vz, r_eff, cohesive, prm, dt,
                  sx, sy, sz, flags, a_prev, damp_cap, two_step_jkr=False):
    """Total force of one contact on particle i (SPEC 2.1-2.4).

    Args:
        nx, ny, nz: unit normal from j (or the wall) to i.
        xi: overlap (m), negative for a gap.
        vx, vy, vz: velocity of i relative to j at the contact point, rotation included (m/s).
        r_eff: effective radius R* (m); R_i for a wall.
        cohesive: apply JKR and van der Waals (needs gamma > 0).
        prm: law parameter vector (see ``law_parameters``).
        dt: time increment for the tangential spring (s); 0 re-evaluates without advancing.
        sx, sy, sz: stored tangential spring displacement (m).
        flags: history bits (FLAG_TOUCH, FLAG_NECK).
        a_prev: JKR contact radius at the previous evaluation (m), 0 if none.
        damp_cap: largest normal dashpot coefficient (kg/s), ``damping_cap``; the
            tangential dashpot is capped at prm[P_TANGENTIAL_CAP] x damp_cap.
        two_step_jkr: (a constant where called) the JKR radius by ``_jkr_radius_two_steps``;
            where that does not converge the returned a is -1 and the caller must evaluate the
            pair again without it (the vectorised cohesive pair loop).

    Returns:
        (fx, fy, fz, tx, ty, tz, sx, sy, sz, flags, a): total force on i (N), its tangential
        part (N, for the torques) and the updated history.
    """
    fn = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    if xi > 0.0:
        v_n = vx * nx + vy * ny + vz * nz
        sqrt_rxi = math.sqrt(r_eff * xi)
        f_hertz = hertz_normal_force(xi, -v_n, sqrt_rxi, prm[P_E_STAR], prm[P_A_N], damp_cap)
        fn = f_hertz
        # tangential relative velocity
        vtx = vx - v_n * nx
        vty = vy - v_n * ny
        vtz = vz - v_n * nz
        if flags & FLAG_TOUCH:
            # keep the stored spring in the current tangent plane, preserving its length
            s_old2 = sx * sx + sy * sy + sz * sz
            s_n = sx * nx + sy * ny + sz * nz
            sx -= s_n * nx
            sy -= s_n * ny
            sz -= s_n * nz
            s_new2 = sx * sx + sy * sy + sz * sz
            s_n2 = s_n * s_n
            # scale = sqrt(s_old2 / s_new2) = sqrt(1 + q), q = s_n2 / s_new2; the contact
            # normal turns slowly, so q is usually tiny: below 1e-16 the scale is 1 to
            # round-off, below 1e-8 its Taylor form 1 + q/2 is exact to 1e-17
            if s_n2 > 1e-16 * s_old2 and s_new2 > 0.0:
                q = s_n2 / s_new2
                scale = 1.0 + 0.5 * q if q < 1e-8 else math.sqrt(1.0 + q)
                sx *= scale
                sy *= scale
                sz *= scale
        else:
            sx = 0.0
            sy = 0.0
            sz = 0.0
        flags |= FLAG_TOUCH
        sx += vtx * dt
        sy += vty * dt
        sz += vtz * dt
        k_t = 8.0 * prm[P_G_STAR] * sqrt_rxi
        eta_t = prm[P_A_T] * sqrt_rxi
        cap_t = prm[P_TANGENTIAL_CAP] * damp_cap
        eta_t = eta_t if eta_t < cap_t else cap_t
        tx = -k_t * sx - eta_t * vtx
        ty = -k_t * sy - eta_t * vty
        tz = -k_t * sz - eta_t * vtz
        f_cap = prm[P_MU] * f_hertz
        t2 = tx * tx + ty * ty + tz * tz
        if t2 > f_cap * f_cap:
            # sliding: the force is scaled onto the cap (by cap / |F_t|) and the spring
            # alone sits exactly on it: s = -F_t,capped / k_t (one division for both)
            w = f_cap / (math.sqrt(t2) * k_t)
            sx = -tx * w
            sy = -ty * w
            sz = -tz * w
            scale = w * k_t
            tx *= scale
            ty *= scale
            tz *= scale
    elif flags & FLAG_TOUCH:
        flags &= ~FLAG_TOUCH
        sx = 0.0
        sy = 0.0
        sz = 0.0
    a = 0.0
    if cohesive:
        c = prm[P_JKR_C]
        if flags & FLAG_NECK:
            if _neck_breaks(xi, r_eff, c):
                flags &= ~FLAG_NECK
        elif xi >= 0.0:
            flags |= FLAG_NECK
            a_prev = 0.0
        ok = 1.0
        if flags & FLAG_NECK:
            if two_step_jkr:
                a, sqrt_a, ok = _jkr_radius_two_steps(xi, r_eff, c, a_prev)
            else:
                a, sqrt_a = _jkr_radius(xi, r_eff, c, a_prev)
            fn -= prm[P_JKR_FORCE] * a * sqrt_a  # jkr_adhesive_force
        if xi > 0.0:
            fn -= prm[P_VDW_CONTACT] * r_eff  # vdw_force in contact
        else:
            fn -= vdw_force(xi, r_eff, prm[P_HAMAKER], prm[P_D_MIN], prm[P_D_MAX])
        if two_step_jkr:
            a = a if ok > 0.0 else -1.0
    return (fn * nx + tx, fn * ny + ty, fn * nz + tz, tx, ty, tz, sx, sy, sz, flags, a)


@njit(cache=True, inline="always")
def _in_tangent_plane(sx, sy, sz, nx, ny, nz):
    """A stored spring (m) projected into the tangent plane of ``n`` and rescaled to its length
    (as the tangential spring of ``contact_force``)."""
    s_old2 = sx * sx + sy * sy + sz * sz
    s_n = sx * nx + sy * ny + sz * nz
    sx -= s_n * nx
    sy -= s_n * ny
    sz -= s_n * nz
    s_new2 = sx * sx + sy * sy + sz * sz
    if s_n * s_n > 1e-16 * s_old2 and s_new2 > 0.0:
        scale = math.sqrt(s_old2 / s_new2)
        sx *= scale
        sy *= scale
        sz *= scale
    return sx, sy, sz


@njit(cache=True, inline="always")
def resistance_torque(nx, ny, nz, xi, vx, vy, vz, wx, wy, wz, r_eff, prm, dt, rx, ry, rz, phi, damp_cap):
    """Rolling and twisting resistance torque (N m) of one contact on particle i; a partner
    particle j gets the opposite, a wall nothing (docs/engine.md, "Rolling and twisting resistance").

    Rolling (EPSD2 stiffness, LIGGGHTS ``rolling_friction epsd2``, in the spring-dashpot form of
    LAMMPS ``rolling sds``): rolling velocity v_r = R* (w_i - w_j) x n, rolling displacement
    psi += v_r dt kept in the tangent plane, F_r = -k_t psi - eta_t v_r with the Mindlin
    stiffness k_t = 8 G* sqrt(R* xi) and the tangential dashpot eta_t (capped as there), capped at
    |F_r| <= mu_r F_n (F_n the Hertz force; on the cap the spring alone sits on it); torque on i
    R* n x F_r, so |M_r| <= mu_r R* F_n. Twisting (Marshall 2009, LAMMPS ``twisting marshall``):
    phi += (w_i - w_j).n dt, M_t = -k_tw phi - eta_tw w_n, k_tw = k_t a^2 / 2,
    eta_tw = eta_t a^2 / 2 (a^2 = R* xi, the Hertz contact radius), capped at 2/3 mu a F_n;
    torque on i M_t n. Both switch off with prm[P_MU_ROLL] = 0, prm[P_TWIST] = 0.

    Args: n (unit, j -> i), xi overlap (m), v (m/s) velocity of i relative to j at the contact
    point (for the Hertz dashpot), w (rad/s) w_i - w_j (w_i at a wall), r_eff R* (m), dt (s;
    0 re-evaluates without advancing), rx, ry, rz rolling displacement (m), phi twist (rad),
    damp_cap as for ``contact_force``.

    Returns (mx, my, mz, rx, ry, rz, phi): the torque on i and the updated history (zero once
    the overlap ends).
    """
    if xi <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    sqrt_rxi = math.sqrt(r_eff * xi)
    v_n = vx * nx + vy * ny + vz * nz
    f_hertz = hertz_normal_force(xi, -v_n, sqrt_rxi, prm[P_E_STAR], prm[P_A_N], damp_cap)
    k_t = 8.0 * prm[P_G_STAR] * sqrt_rxi
    eta_t = prm[P_A_T] * sqrt_rxi
    cap_t = prm[P_TANGENTIAL_CAP] * damp_cap
    eta_t = eta_t if eta_t < cap_t else cap_t
    mx = 0.0
    my = 0.0
    mz = 0.0
    mu_r = prm[P_MU_ROLL]
    if mu_r > 0.0:
        vrx = r_eff * (wy * nz - wz * ny)
        vry = r_eff * (wz * nx - wx * nz)
        vrz = r_eff * (wx * ny - wy * nx)
        rx, ry, rz = _in_tangent_plane(rx, ry, rz, nx, ny, nz)
        rx += vrx * dt
        ry += vry * dt
        rz += vrz * dt
        fx = -k_t * rx - eta_t * vrx
        fy = -k_t * ry - eta_t * vry
        fz = -k_t * rz - eta_t * vrz
        f_cap = mu_r * f_hertz
        f2 = fx * fx + fy * fy + fz * fz
        if f2 > f_cap * f_cap:
            w = f_cap / (math.sqrt(f2) * k_t)
            rx = -fx * w
            ry = -fy * w
            rz = -fz * w
            scale = w * k_t
            fx *= scale
            fy *= scale
            fz *= scale
        mx = r_eff * (ny * fz - nz * fy)
        my = r_eff * (nz * fx - nx * fz)
        mz = r_eff * (nx * fy - ny * fx)
    if prm[P_TWIST] > 0.0:
        w_n = wx * nx + wy * ny + wz * nz
        a2 = r_eff * xi
        k_tw = 0.5 * k_t * a2
        phi += w_n * dt
        m_t = -k_tw * phi - 0.5 * eta_t * a2 * w_n
        m_cap = 2.0 / 3.0 * prm[P_MU] * math.sqrt(a2) * f_hertz
        if abs(m_t) > m_cap:
            m_t = m_cap if m_t > 0.0 else -m_cap
            phi = -m_t / k_tw
        mx += m_t * nx
        my += m_t * ny
        mz += m_t * nz
    return mx, my, mz, rx, ry, rz, phi
