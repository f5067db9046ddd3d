"""The contact model of SPEC.md section 2 expressed in LAMMPS `pair_style granular` terms.

**Damping per radius class (SPEC 2.1, 2.2).** SPEC 2.1 damps the normal force with
(3/2) A_n rho_H sqrt(xi) dxi/dt = 2 A_n E* a dxi/dt (a = sqrt(R* xi) the Hertz contact
radius), independent of the masses. LAMMPS `damping viscoelastic` uses
eta_0 m_eff a dxi/dt (gran_sub_mod_damping: prefactor = damp * meff * contact_radius; for a
wall meff = m_i). The two coincide for a pair when eta_0 = 2 A_n E* / m_eff(R_i, R_j). LAMMPS
takes eta_0 per pair of atom types, so the particles get atom types by radius class and every
pair of classes (k, l) its own

    eta_0(k, l) = 2 A_n E* / m_eff,kl,   m_eff,kl = sqrt(m_eff(lo_k, lo_l) m_eff(hi_k, hi_l))

(the geometric middle of the reduced masses the class pair spans, which halves the largest
relative error). A particle pair inside the cell is then damped with 2 A_n E* m_eff/m_eff,kl,
at most exp(+-3 h) off for classes of half-width h in ln R; the restitution moves by
S = -d ln e / d ln(damping) times that. S depends only on the dimensionless damping
x = 3/2 A_n (rho_H/m_eff)^(2/5) v^(1/5) of the viscoelastic law (it grows with x, so with
small particles and fast impacts); the classes are placed from R_min upwards with
h = tolerance / (3 S(x)) for an equal pair at the design speed (`radius_classes`).
Mindlin's tangential damping in LAMMPS is x_gamma_t times the same prefactor, with
x_gamma_t = 1 equal to SPEC 2.2's A_t sqrt(R* xi) = 2 A_n E* a, so it follows the classes too.

Walls (`fix wall/gran`) take one coefficient set per fix and a fix acts on a group; LAMMPS
allows 32 groups, so the walls get at most MAX_WALL_CLASSES groups, each a run of consecutive
types, with eta_0 = 2 A_n E* / sqrt(m(lo) m(hi)) (`wall_classes`).

**Van der Waals (SPEC 2.4)** is `pair_style lepton/sphere` overlaid on granular
(`pair_style hybrid/overlay`): one expression of the centre distance r and the two radii
(radi, radj), so it is SPEC's force for every pair, with no binning; the classes only set
the cutoff of each type pair (R_hi,k + R_hi,l + D_max). At walls it is `fix addforce` with
atom-style variables of the particle radius and position (`wall_vdw_commands`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from powderbed.materials import Material

#: relative restitution error the damping classes are sized for (issue 16 asks for < 2 % overall)
DAMPING_TOLERANCE = 0.015
#: the fastest head-on impact the damping classes are sized for (m/s)
DAMPING_DESIGN_SPEED = 0.1
#: LAMMPS allows 32 groups; "all" and the deck's own leave this many for the wall classes
MAX_WALL_CLASSES = 28


@lru_cache(maxsize=1)
def _restitution_table() -> tuple[np.ndarray, np.ndarray]:
    """(ln x, ln e) of the dimensionless viscoelastic collision u'' = -u^1.5 - x u^0.5 u' (force >= 0)."""
    from scipy.integrate import solve_ivp

    ln_x = np.linspace(math.log(1e-3), math.log(30.0), 36)
    ln_e = np.empty_like(ln_x)

    def separated(_t, y):
        return y[0]
    separated.terminal, separated.direction = True, -1
    for k, x in enumerate(np.exp(ln_x)):
        def rhs(_t, y, x=x):
            u, w = y
            root = math.sqrt(max(u, 0.0))
            return [w, -max(0.0, root * (u + x * w))]
        sol = solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], method="DOP853", rtol=1e-9, atol=1e-13,
                        events=separated, first_step=1e-6)
        ln_e[k] = math.log(-sol.y_events[0][0][1])
    return ln_x, ln_e


def restitution_sensitivity(x: float) -> float:
    """S = -d ln e / d ln x of the viscoelastic (Hertz) collision at dimensionless damping x."""
    ln_x, ln_e = _restitution_table()
    slope = -np.gradient(ln_e, ln_x)
    return float(np.interp(math.log(x), ln_x, slope))


def damping_parameter(material: Material, r_eff: float, m_eff: float, speed: float) -> float:
    """x = 3/2 A_n (rho_H / m_eff)^(2/5) v^(1/5) (dimensionless): restitution is e(x) alone."""
    rho_h = 4.0 / 3.0 * material.effective_modulus * math.sqrt(r_eff)
    return 1.5 * material.normal_dissipation * (rho_h / m_eff) ** 0.4 * speed**0.2


def reduced_mass(material: Material, r_i: float, r_j: float | None) -> float:
    """m_eff of two spheres (kg), or m_i for a sphere on a wall (r_j None)."""
    m_i = material.particle_mass(r_i)
    if r_j is None:
        return m_i
    m_j = material.particle_mass(r_j)
    return m_i * m_j / (m_i + m_j)


def viscoelastic_damping(material: Material, m_eff: float) -> float:
    """LAMMPS viscoelastic eta_0 (1/(m s)) equal to SPEC 2.1's damping for reduced mass m_eff: 2 A_n E* / m_eff."""
    return 2.0 * material.normal_dissipation * material.effective_modulus / m_eff


@dataclass(frozen=True)
class RadiusClasses:
    """Radius classes = LAMMPS atom types 1..n: type k holds radii in [edges[k-1], edges[k]) (m).

    `wall_groups` are the (first, last) type ranges that share one wall fix.
    """

    edges: tuple[float, ...]
    wall_groups: tuple[tuple[int, int], ...]

    @property
    def n(self) -> int:
        return len(self.edges) - 1

    def bounds(self, k: int) -> tuple[float, float]:
        """(lo, hi) radius of type k (1-based) (m)."""
        return self.edges[k - 1], self.edges[k]

    def type_of(self, radii: np.ndarray) -> np.ndarray:
        """LAMMPS atom type (1..n) of each radius (m); radii outside the edges go to the end classes."""
        inner = np.asarray(self.edges[1:-1], dtype=np.float64)
        return np.searchsorted(inner, np.asarray(radii, dtype=np.float64), side="right") + 1

    def pair_damping(self, material: Material, k: int, l: int) -> float:
        """eta_0 of type pair (k, l): 2 A_n E* / sqrt(m_eff(lo_k, lo_l) m_eff(hi_k, hi_l))."""
        (lo_k, hi_k), (lo_l, hi_l) = self.bounds(k), self.bounds(l)
        m_eff = math.sqrt(reduced_mass(material, lo_k, lo_l) * reduced_mass(material, hi_k, hi_l))
        return viscoelastic_damping(material, m_eff)

    def wall_damping(self, material: Material, group: int) -> float:
        """eta_0 of wall group `group` (0-based): 2 A_n E* / sqrt(m(lo) m(hi)) over its types."""
        first, last = self.wall_groups[group]
        lo, hi = self.bounds(first)[0], self.bounds(last)[1]
        return viscoelastic_damping(material, math.sqrt(material.particle_mass(lo) * material.particle_mass(hi)))

    def pair_radius(self, k: int, l: int) -> float:
        """R* (m) of type pair (k, l) from the classes' geometric-mean radii."""
        r_k, r_l = math.sqrt(math.prod(self.bounds(k))), math.sqrt(math.prod(self.bounds(l)))
        return r_k * r_l / (r_k + r_l)

    def wall_radius(self, group: int) -> float:
        """R* = R (m) of wall group `group` (0-based): the geometric mean of its radius range."""
        first, last = self.wall_groups[group]
        return math.sqrt(self.bounds(first)[0] * self.bounds(last)[1])

    def pair_cutoff(self, material: Material, k: int, l: int) -> float:
        """Centre-distance cutoff of the van der Waals overlay for type pair (k, l) (m)."""
        return self.bounds(k)[1] + self.bounds(l)[1] + material.vdw_max_distance


def _class_error(material: Material, lo: float, hi: float, speed: float, wall: bool) -> float:
    """Largest relative restitution error of an equal pair (or a wall) in a class [lo, hi]: 1.5 S ln(hi/lo)."""
    x = damping_parameter(material, lo if wall else lo / 2, reduced_mass(material, lo, None if wall else lo), speed)
    return 1.5 * restitution_sensitivity(x) * math.log(hi / lo)


def radius_classes(material: Material, r_min: float, r_max: float, tolerance: float = DAMPING_TOLERANCE,
                   speed: float = DAMPING_DESIGN_SPEED, max_wall_classes: int = MAX_WALL_CLASSES) -> RadiusClasses:
    """Radius classes covering [r_min, r_max] (m) whose damping error moves restitution by <= `tolerance`.

    Pair classes: from r_min up, each class spans ln(hi/lo) = 2 h with 3 h S(x(lo)) = tolerance
    at impact speed `speed` (m/s); the last one ends at r_max. Wall groups: runs of consecutive
    classes, at most `max_wall_classes`, with the smallest largest error (`wall_classes`).
    With tolerance = inf there is one class.
    """
    if not 0 < r_min <= r_max:
        raise ValueError(f"radius classes need 0 < r_min <= r_max, got {r_min}, {r_max}")
    edges = [r_min]
    while edges[-1] < r_max and math.isfinite(tolerance):
        lo = edges[-1]
        x = damping_parameter(material, lo / 2, reduced_mass(material, lo, lo), speed)
        edges.append(lo * math.exp(tolerance / (1.5 * restitution_sensitivity(x))))
    if len(edges) == 1:
        edges.append(r_max)
    edges[-1] = r_max * (1 + 1e-12)  # r_max itself falls in the last class
    groups = wall_classes(material, edges, speed, max_wall_classes)
    return RadiusClasses(edges=tuple(edges), wall_groups=groups)


def wall_classes(material: Material, edges: list[float], speed: float,
                 max_groups: int) -> tuple[tuple[int, int], ...]:
    """At most `max_groups` runs of consecutive types (1-based, inclusive) minimising the largest wall error."""
    n = len(edges) - 1
    if n <= max_groups:
        return tuple((k, k) for k in range(1, n + 1))

    def greedy(bound: float) -> list[tuple[int, int]]:
        runs, first = [], 1
        for k in range(1, n + 1):
            if k > first and _class_error(material, edges[first - 1], edges[k], speed, wall=True) > bound:
                runs.append((first, k - 1))
                first = k
        return runs + [(first, n)]

    low, high = 0.0, _class_error(material, edges[0], edges[-1], speed, wall=True)
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if len(greedy(mid)) <= max_groups else (mid, high)
    return tuple(greedy(high))


#: overlap (in R*) at which the constant LAMMPS rolling spring matches the engine's k_t(xi)
ROLLING_REFERENCE_OVERLAP = 0.005


def resistance_models(material: Material, r_eff: float) -> str:
    """`rolling sds k gamma mu_r twisting marshall` for contacts of effective radius `r_eff` (m),
    or "" without rolling / twisting resistance (docs/lammps.md: what matches the engine).

    LAMMPS's k_roll and gamma_roll are constants; the engine's are the Mindlin k_t = 8 G* sqrt(R* xi)
    and dashpot A_t sqrt(R* xi): they are taken at xi = ROLLING_REFERENCE_OVERLAP R*.
    """
    words = []
    if material.rolling_friction > 0:
        root = r_eff * math.sqrt(ROLLING_REFERENCE_OVERLAP)
        words.append(f"rolling sds {8.0 * material.effective_shear_modulus * root:.10g} "
                     f"{material.tangential_dissipation * root:.10g} {material.rolling_friction:.10g}")
    if material.twisting_resistance:
        words.append("twisting marshall")
    return " ".join(words)


def granular_model(material: Material, eta0: float, cohesive: bool | None = None, r_eff: float = 0.0) -> str:
    """The sub-model list of `pair_coeff i j granular ...` or `fix wall/gran granular ...` (SI units).

    Normal: hertz/material E eta_0 nu (or jkr E eta_0 nu gamma when cohesive); damping viscoelastic;
    tangential mindlin with k_t from E and nu (NULL), x_gamma_t = 1 and friction mu. Without
    cohesion `limit_damping` keeps the normal force repulsive, as SPEC 2.1's max(0, ...). With
    rolling / twisting resistance `resistance_models` at `r_eff` (m), the contacts' R*.
    """
    cohesive = material.surface_energy > 0 if cohesive is None else cohesive
    elastic = f"{material.youngs_modulus:.10g} {eta0:.10g} {material.poisson_ratio:.10g}"
    if cohesive:
        if material.surface_energy <= 0:
            raise ValueError("a cohesive LAMMPS model needs material.surface_energy > 0")
        normal = f"jkr {elastic} {material.surface_energy:.10g}"
    else:
        normal = f"hertz/material {elastic}"
    line = f"{normal} damping viscoelastic tangential mindlin NULL 1.0 {material.friction:.10g}"
    if material.contact_resistance:
        line += " " + resistance_models(material, r_eff)
    if not cohesive:
        line += " limit_damping"
    return line


def vdw_pair_expression(material: Material) -> str:
    """Lepton energy of SPEC 2.4 in r (centre distance), radi, radj (SI); its -d/dr is the force.

    With s = r - radi - radj (the gap, -xi): U = -A_H R*/6 [1/(max(s,0) + D_min) - min(s,0)/D_min^2]:
    attraction A_H R*/(6 (s + D_min)^2) across a gap, A_H R*/(6 D_min^2) in contact. There is no
    step at D_max in the expression: lepton parses and compiles it at every time step, and a step
    doubled that cost; the pair cutoff ends the tail instead (`pair_coeff_commands`).
    """
    a6 = material.hamaker_constant / 6.0
    d_min = material.vdw_min_distance
    return f"-{a6:.10g}*q*(1/(max(s,0)+{d_min:.10g})-min(s,0)*{1 / d_min**2:.10g});s=r-radi-radj;q=radi*radj/(radi+radj)"


#: the overlay's expression in a cohesionless phase of a cohesive run (with a cutoff of 0)
ZERO_OVERLAY = "0*r"


def pair_style_command(material: Material, classes: RadiusClasses) -> str:
    """`pair_style granular`, or with cohesive material `hybrid/overlay granular lepton/sphere` (SPEC 2.4).

    Issued once: a later `pair_style` would reset the contact histories, so a cohesionless phase
    of a cohesive run keeps the overlay and scales it to zero (`pair_coeff_commands`).
    """
    if material.surface_energy <= 0:
        return "pair_style granular"
    return f"pair_style hybrid/overlay granular lepton/sphere {classes.pair_cutoff(material, classes.n, classes.n):.10g}"


def pair_coeff_commands(material: Material, classes: RadiusClasses, cohesive: bool,
                        present: set[int] | None = None) -> list[str]:
    """`pair_coeff k l ...` of every type pair: granular with the class pair's damping, plus the vdW overlay.

    For the style of `pair_style_command`; `cohesive` False (a cohesionless phase) gives hertz/material
    and a zero overlay. `present`: only these types have atoms (a probe of a few spheres), so the
    other pairs get one wildcard line instead of a line each.
    """
    kinds = range(1, classes.n + 1) if present is None else sorted(present)
    pairs = [(k, l) for k in kinds for l in kinds if l >= k]
    hybrid = material.surface_energy > 0
    sub = "granular " if hybrid else ""

    def model(k: int, l: int) -> str:
        return granular_model(material, classes.pair_damping(material, k, l), cohesive, classes.pair_radius(k, l))

    lines = [] if present is None else [f"pair_coeff * * {sub}{model(1, 1)}"]
    lines += [f"pair_coeff {k} {l} {sub}{model(k, l)}" for k, l in pairs]
    if not hybrid:
        return lines
    if not cohesive:
        # a cutoff of 0 leaves the overlay no pair to evaluate: lepton evaluating "0*r" for every pair in
        # range made a cohesionless step 2.4x slower than a cohesive one (docs/lammps.md)
        return lines + [f'pair_coeff * * lepton/sphere "{ZERO_OVERLAY}" 0']
    # lepton parses its expression at every pair_coeff (milliseconds), so the cutoffs go by blocks of
    # types (the wall groups), each block pair with the cutoff of its largest radii: smaller spheres of
    # a block feel the tail a little beyond D_max, up to 2 (R_hi - R) further, where it is below
    # (D_min / D_max)^2 ~ 3e-8 of the contact value
    expression = vdw_pair_expression(material)
    blocks = classes.wall_groups
    if present is not None:
        lines.append(f'pair_coeff * * lepton/sphere "{expression}" {classes.pair_cutoff(material, classes.n, classes.n):.10g}')
        blocks = tuple(block for block in blocks if any(block[0] <= kind <= block[1] for kind in present))
    for a, (first_a, last_a) in enumerate(blocks):
        for first_b, last_b in blocks[a:]:
            cutoff = classes.pair_cutoff(material, last_a, last_b)
            lines.append(f'pair_coeff {first_a}*{last_a} {first_b}*{last_b} lepton/sphere "{expression}" {cutoff:.10g}')
    return lines


def wall_group_commands(classes: RadiusClasses) -> list[str]:
    """`group wall_g type first:last` for every wall group (defined once, before the wall fixes)."""
    return [f"group wall_{g} type {first}:{last}" for g, (first, last) in enumerate(classes.wall_groups, start=1)]


def wall_fix_commands(material: Material, classes: RadiusClasses, fix_id: str, style: str, wall_args: str,
                      cohesive: bool) -> list[str]:
    """One `fix <fix_id>_g wall_g <style> granular <model> <wall_args>` per wall group, with its damping."""
    return [f"fix {fix_id}_{g} wall_{g} {style} granular "
            f"{granular_model(material, classes.wall_damping(material, g - 1), cohesive, classes.wall_radius(g - 1))}"
            f" {wall_args}"
            for g in range(1, len(classes.wall_groups) + 1)]


def wall_fix_ids(classes: RadiusClasses, fix_id: str) -> list[str]:
    """The ids `wall_fix_commands` gives its fixes (for `unfix`)."""
    return [f"{fix_id}_{g}" for g in range(1, len(classes.wall_groups) + 1)]


def wall_vdw_commands(material: Material, floor: bool, blade: tuple[str, float, float] | None,
                      max_radius: float | None = None) -> list[str]:
    """SPEC 2.4 at the walls as `fix addforce` with atom-style variables of radius and position (SI).

    floor: the plane z = 0 (gap z - R). blade: (variable name of the front face x, thickness,
    bottom edge height H) of the plate x_front - t <= x <= x_front, z >= H; the gap is the
    distance to the closest point of that cross-section minus R, the force points to it.
    Force magnitude A_H R/(6 (max(s,0) + D_min)^2) for gap s <= D_max (R* = R at a wall).

    With ``max_radius`` (m; the largest particle's radius) each fix acts on a dynamic group, the
    particles whose centres lie within max_radius + D_max of the wall (a region, checked every
    step), so that LAMMPS evaluates the variables only for them: on the 4739-particle bonded heap
    of the W = 0.25 mm reference slice the variables over every atom took 40 % of the step.
    """
    a6 = material.hamaker_constant / 6.0
    d_min, d_max = material.vdw_min_distance, material.vdw_max_distance

    def magnitude(gap: str) -> str:
        return f"{a6:.10g}*radius/((({gap})>0)*({gap})+{d_min:.10g})^2*(({gap})<={d_max:.10g})"

    # the zones reach 1 % beyond the largest particle's range, so round-off never leaves one out
    reach = None if max_radius is None else 1.01 * (max_radius + d_max)
    lines: list[str] = []
    if floor:
        group = "all"
        if reach is not None:
            group = "vdw_floor_near"
            lines += [f"region vdw_floor_zone block INF INF INF INF INF {reach:.10g} units box",
                      f"group {group} dynamic all region vdw_floor_zone every 1"]
        lines += [f"variable vdw_floor_fz atom -{magnitude('z-radius')}",
                  f"fix vdw_floor {group} addforce 0.0 0.0 v_vdw_floor_fz"]
    if blade is not None:
        front, thickness, height = blade
        back = f"(v_{front}-{thickness:.10g})"
        group = "all"
        if reach is not None:
            # a block around the plate's cross-section that moves with the front face (displacement v_front)
            group = "vdw_blade_near"
            lines += [f"region vdw_blade_zone block {-thickness - reach:.10g} {reach:.10g} INF INF "
                      f"{height - reach:.10g} INF move v_{front} NULL NULL units box",
                      f"group {group} dynamic all region vdw_blade_zone every 1"]
        lines += [
            f"variable vdw_blade_ux atom (x>v_{front})*(x-v_{front})+(x<{back})*(x-{back})",
            f"variable vdw_blade_uz atom (z<{height:.10g})*(z-{height:.10g})",
            "variable vdw_blade_d atom sqrt(v_vdw_blade_ux^2+v_vdw_blade_uz^2)",
            f"variable vdw_blade_f atom (v_vdw_blade_d>0)*{magnitude('v_vdw_blade_d-radius')}"
            "/(v_vdw_blade_d+(v_vdw_blade_d<=0))",
            "variable vdw_blade_fx atom -v_vdw_blade_f*v_vdw_blade_ux",
            "variable vdw_blade_fz atom -v_vdw_blade_f*v_vdw_blade_uz",
            f"fix vdw_blade {group} addforce v_vdw_blade_fx 0.0 v_vdw_blade_fz",
        ]
    return lines


def required_packages(material: Material) -> tuple[str, ...]:
    """LAMMPS packages the deck for `material` needs: GRANULAR, and LEPTON (lepton/sphere) with cohesion."""
    return ("GRANULAR", "LEPTON") if material.surface_energy > 0 else ("GRANULAR",)


def package_note(material: Material) -> str:
    """The deck's first command: print the packages it needs.

    A LAMMPS build without one stops at the first command of that package (`pair_style` right after
    `read_data`) with its own message "Unrecognized pair style 'lepton/sphere' is part of the LEPTON
    package which is not enabled in this LAMMPS binary"; the note says beforehand what to build.
    """
    return f'print "powderbed deck: needs the LAMMPS packages {" ".join(required_packages(material))}"'


def jkr_pulloff_distance(material: Material, r_eff: float) -> float:
    """Separation at which LAMMPS `jkr` breaks a neck: (3 pi^2 gamma^2 R* / (16 E*^2))^(1/3) (m).

    SPEC 2.3's xi_t = (27 pi^2 gamma^2 R* / (16 E*^2))^(1/3) is 3^(2/3) = 2.08 times larger.
    """
    e_star = material.effective_modulus
    return (3.0 * math.pi**2 * material.surface_energy**2 * r_eff / (16.0 * e_star**2)) ** (1.0 / 3.0)
