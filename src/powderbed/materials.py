"""Material parameters (SPEC.md section 1) and the quantities derived from them.

All values are SI: kg/m^3, Pa, s, J/m^2, m.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

#: gravitational acceleration along -z (m/s^2), SPEC.md 1
GRAVITY = 9.81


@dataclass(frozen=True)
class Material:
    """One particle material; walls use the same material (SPEC.md 2.5).

    Attributes (SI units):
        density: particle density rho_p (kg/m^3)
        youngs_modulus: E (Pa)
        poisson_ratio: nu (-)
        friction: sliding friction coefficient mu (-)
        normal_dissipation: A_n (s)
        surface_energy: gamma (J/m^2); 0 disables JKR and van der Waals
        vdw_min_distance: D_min (m)
        vdw_max_distance: D_max (m)
        rolling_friction: coefficient of rolling resistance mu_r (-): the rolling torque is
            capped at mu_r R* F_n (docs/engine.md); 0 (the default, SPEC.md 2.2) switches it off
        twisting_resistance: resist the relative spin about the contact normal (Marshall's
            twisting spring, capped at 2/3 mu a F_n); off by default
    """

    density: float = 4430.0
    youngs_modulus: float = 2.30e6
    poisson_ratio: float = 0.40
    friction: float = 0.10
    normal_dissipation: float = 5e-6
    surface_energy: float = 0.0
    vdw_min_distance: float = 1.65e-10
    vdw_max_distance: float = 1e-6
    rolling_friction: float = 0.0
    twisting_resistance: bool = False

    def __post_init__(self) -> None:
        checks = {
            "density": self.density > 0,
            "youngs_modulus": self.youngs_modulus > 0,
            "poisson_ratio": -1.0 < self.poisson_ratio < 0.5,
            "friction": self.friction >= 0,
            "normal_dissipation": self.normal_dissipation >= 0,
            "surface_energy": self.surface_energy >= 0,
            "vdw_min_distance": self.vdw_min_distance > 0,
            "vdw_max_distance": self.vdw_max_distance >= 0,
            "rolling_friction": self.rolling_friction >= 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                allowed = "in (-1, 0.5)" if name == "poisson_ratio" else (
                    ">= 0" if name in ("friction", "normal_dissipation", "surface_energy", "vdw_max_distance",
                                       "rolling_friction") else "> 0")
                raise ValueError(f"Material.{name} = {value!r} is invalid: it must be finite and {allowed}")
        if not isinstance(self.twisting_resistance, bool):
            raise ValueError(f"Material.twisting_resistance = {self.twisting_resistance!r} must be True or False")

    # ---- derived quantities (identical materials i, j) -------------------
    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) (Pa)."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def effective_modulus(self) -> float:
        """E* = [(1-nu_i^2)/E_i + (1-nu_j^2)/E_j]^-1 (Pa)."""
        return 1.0 / (2.0 * (1.0 - self.poisson_ratio**2) / self.youngs_modulus)

    @property
    def effective_shear_modulus(self) -> float:
        """G* = [(2-nu_i)/G_i + (2-nu_j)/G_j]^-1 (Pa)."""
        return 1.0 / (2.0 * (2.0 - self.poisson_ratio) / self.shear_modulus)

    @property
    def tangential_dissipation(self) -> float:
        """A_t = 2 A_n E* (Pa s), SPEC.md 2.2."""
        return 2.0 * self.normal_dissipation * self.effective_modulus

    @property
    def hamaker_constant(self) -> float:
        """A_H = 24 pi D_min^2 gamma (J)."""
        return 24.0 * math.pi * self.vdw_min_distance**2 * self.surface_energy

    def rayleigh_time(self, radius: float) -> float:
        """Rayleigh time t_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766) (s), SPEC.md 2.6."""
        return math.pi * radius * math.sqrt(self.density / self.shear_modulus) / (
            0.1631 * self.poisson_ratio + 0.8766
        )

    def default_time_step(self, min_radius: float) -> float:
        """Default dt = 0.2 t_R(R_min) (s), SPEC.md 2.6."""
        return 0.2 * self.rayleigh_time(min_radius)

    def hertz_contact_time(self, r_i: float, r_j: float, impact_speed: float) -> float:
        """Elastic Hertz contact duration of a head-on pair (s).

        t_c = 3.2185 (m*^2 / (rho_H^2 v))^(1/5) with rho_H = 4/3 E* sqrt(R*) and m* the
        reduced mass; 3.2185 = 2 (5/4)^(2/5) * (2/5) B(2/5, 1/2). Pass r_j <= 0 for a wall.
        """
        r_eff = r_i * r_j / (r_i + r_j) if r_j > 0 else r_i
        m_i = self.particle_mass(r_i)
        m_eff = m_i if r_j <= 0 else m_i * self.particle_mass(r_j) / (m_i + self.particle_mass(r_j))
        rho_h = 4.0 / 3.0 * self.effective_modulus * math.sqrt(r_eff)
        gamma_ratio = math.gamma(2.0 / 5.0) / math.gamma(9.0 / 10.0)
        coeff = math.sqrt(math.pi) * gamma_ratio * 2.0 / 5.0 * (5.0 / 4.0) ** 0.4 * 2.0
        return coeff * (m_eff**2 / (rho_h**2 * impact_speed)) ** 0.2

    def particle_mass(self, radius: float) -> float:
        """m = 4/3 pi R^3 rho_p (kg)."""
        return 4.0 / 3.0 * math.pi * radius**3 * self.density

    @property
    def contact_resistance(self) -> bool:
        """Rolling or twisting resistance is on (the contacts then carry their extra history)."""
        return self.rolling_friction > 0 or self.twisting_resistance

    def with_surface_energy(self, gamma: float) -> "Material":
        """Copy of this material with another surface energy (J/m^2)."""
        return replace(self, surface_energy=gamma)

    def to_dict(self) -> dict:
        return asdict(self)


def bond_number(surface_energy: float, reference_diameter: float, density: float, gravity: float = GRAVITY) -> float:
    """Bo = 36 gamma / (rho_p d_ref^2 g) (-), SPEC.md 1. Always report d_ref beside it."""
    return 36.0 * surface_energy / (density * reference_diameter**2 * gravity)
