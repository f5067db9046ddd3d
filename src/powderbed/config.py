"""Scenario configuration: the validated TOML of a spreading run (SPEC.md sections 1 and 3).

Every key carries its unit in its name (``gap_um``, ``length_mm``,
``blade_velocity_mm_s``, ``surface_energy_mJ_m2``).  The defaults reproduce
the reference setup of SPEC.md 3; :func:`preset` returns the named presets
(``reference``, ``quick``).  A config is immutable: :meth:`ScenarioConfig.with_updates`
returns a validated copy.  Every problem in a config raises :class:`ConfigError`
with one readable message that names the key and what is allowed.

Types are strict: ``seed = true``, ``vtk = "yes"`` or ``substrate_cohesion = 1`` are refused
(an integer is accepted where a float is expected), and so are NaN and infinities.  A config
file names what it starts from: either it is complete (as ``powderbed config show`` writes
it) or it sets ``base = "quick"`` / ``base = "reference"`` and the keys it changes; a file
that sets nothing at all is refused rather than silently starting the reference run
(about 19 000 particles, hours).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from powderbed.errors import format_validation_error

from powderbed.materials import Material, bond_number
from powderbed.psd import PSD, LogNormalPSD, TablePSD


class ConfigError(ValueError):
    """A scenario config is invalid; the message names the key and the fix."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, strict=True, allow_inf_nan=False)


def _list_to_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


#: an interval [start, end] (TOML writes it as an array)
Interval = Annotated[tuple[float, float], BeforeValidator(_list_to_tuple)]


class MaterialConfig(_Section):
    """[material]: particle (and wall) material, SPEC.md 1."""

    density_kg_m3: float = Field(4430.0, gt=0, le=1e5, description="particle density rho_p (kg/m^3); Ti-6Al-4V")
    youngs_modulus_MPa: float = Field(
        2.30, gt=0, le=1e6, description="Young's modulus E (MPa), deliberately reduced as usual in DEM")
    poisson_ratio: float = Field(0.40, gt=-1.0, lt=0.5, description="Poisson ratio nu (-)")
    friction: float = Field(
        0.10, ge=0, le=10, description="sliding friction coefficient mu, particle-particle and particle-wall (-)")
    normal_dissipation_s: float = Field(5e-6, ge=0, le=1e-2, description="normal dissipative parameter A_n (s)")
    surface_energy_mJ_m2: float = Field(
        0.1, ge=0, le=100,
        description="surface energy gamma (mJ/m^2); 0 switches JKR and van der Waals off, 0.1 is Ti-6Al-4V")
    vdw_min_distance_angstrom: float = Field(
        1.65, gt=0, le=100, description="van der Waals cut-off distance D_min (Angstrom)")
    vdw_max_distance_um: float = Field(
        1.0, ge=0, le=100, description="van der Waals maximum interaction distance D_max (um)")
    gravity_m_s2: float = Field(9.81, ge=0, le=1e4, description="gravitational acceleration along -z (m/s^2)")
    rolling_friction: float = Field(
        0.0, ge=0, le=10,
        description="coefficient of rolling resistance mu_r (-): the rolling torque is capped at mu_r R* F_n; "
                    "0 (SPEC.md) switches it off")
    twisting_resistance: bool = Field(
        False, description="Marshall twisting resistance to the relative spin about the contact normal (capped "
                           "at 2/3 mu a F_n); false in SPEC.md")

    @model_validator(mode="after")
    def _vdw_range(self) -> "MaterialConfig":
        if self.vdw_max_distance_um * 1e-6 < self.vdw_min_distance_angstrom * 1e-10:
            raise _KeyError("material.vdw_max_distance_um",
                            f"{self.vdw_max_distance_um} um is below the cut-off material.vdw_min_distance_angstrom "
                            f"= {self.vdw_min_distance_angstrom} Angstrom: allowed >= "
                            f"{self.vdw_min_distance_angstrom * 1e-4:g} um")
        return self

    def to_material(self) -> Material:
        """The engine's SI :class:`Material`."""
        return Material(
            density=self.density_kg_m3, youngs_modulus=self.youngs_modulus_MPa * 1e6, poisson_ratio=self.poisson_ratio,
            friction=self.friction, normal_dissipation=self.normal_dissipation_s,
            surface_energy=self.surface_energy_mJ_m2 * 1e-3, vdw_min_distance=self.vdw_min_distance_angstrom * 1e-10,
            vdw_max_distance=self.vdw_max_distance_um * 1e-6, rolling_friction=self.rolling_friction,
            twisting_resistance=self.twisting_resistance,
        )


_LOGNORMAL_DEFAULTS = {"d10_um": 24.0, "d50_um": 37.0, "d90_um": 56.0}
_TRUNCATION_DEFAULTS = {"min_um": 12.0, "max_um": 79.0}


class PSDConfig(_Section):
    """[powder.psd]: particle size distribution by number, SPEC.md 1.

    ``kind = "lognormal"`` takes either d10_um, d50_um, d90_um (the default) or
    median_um and sigma_ln; ``kind = "table"`` takes table_diameter_um and
    table_cumulative_fraction (by number or volume, see table_weighting).
    """

    kind: Literal["lognormal", "table"] = Field("lognormal", description='"lognormal" or "table"')
    d10_um: float | None = Field(
        None, gt=0, description="log-normal: 10 % number percentile D10 (um); with d50_um, d90_um")
    d50_um: float | None = Field(
        None, gt=0, description="log-normal: median D50 (um); sigma_ln = ln(D90/D10) / (2 * 1.2816)")
    d90_um: float | None = Field(None, gt=0, description="log-normal: 90 % number percentile D90 (um)")
    median_um: float | None = Field(
        None, gt=0, description="log-normal, alternative to d10/d50/d90: median diameter (um)")
    sigma_ln: float | None = Field(
        None, gt=0, le=3, description="log-normal, with median_um: standard deviation of ln(d) (-)")
    table_diameter_um: list[float] | None = Field(None, description='table: diameters (um), increasing')
    table_cumulative_fraction: list[float] | None = Field(
        None, description="table: cumulative fraction below each diameter (0..1, ends at 1)")
    table_weighting: Literal["number", "volume"] = Field(
        "number", description='table: "number" or "volume" weighted fractions')
    min_um: float | None = Field(
        None, gt=0, description="truncation: smallest diameter (um); sets the default time step")
    max_um: float | None = Field(
        None, gt=0, description="truncation: largest diameter (um); must fit under the blade gap")
    bond_reference: Literal["number_mean", "median"] = Field(
        "number_mean",
        description='diameter d_ref of the Bond number: "number_mean" (untruncated, SPEC default) or "median"')

    @model_validator(mode="before")
    @classmethod
    def _fill_lognormal_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict) or data.get("kind", "lognormal") != "lognormal":
            return data
        data = dict(data)
        if not any(data.get(k) is not None for k in ("d10_um", "d50_um", "d90_um", "median_um", "sigma_ln")):
            data.update(_LOGNORMAL_DEFAULTS)
        for key, value in _TRUNCATION_DEFAULTS.items():
            data.setdefault(key, value)
        return data

    @model_validator(mode="after")
    def _check_kind(self) -> "PSDConfig":
        percentiles = [self.d10_um, self.d50_um, self.d90_um]
        median_form = [self.median_um, self.sigma_ln]
        table = [self.table_diameter_um, self.table_cumulative_fraction]
        if self.kind == "lognormal":
            if any(v is not None for v in table):
                raise ValueError("table_diameter_um / table_cumulative_fraction need kind = \"table\"")
            has_p, has_m = all(v is not None for v in percentiles), all(v is not None for v in median_form)
            if has_p == has_m or (has_p and any(v is not None for v in median_form)) or (
                    has_m and any(v is not None for v in percentiles)):
                raise ValueError("a log-normal PSD needs either all of d10_um, d50_um, d90_um or both median_um "
                                 "and sigma_ln, not a mix: remove the other form")
            if has_p and not (self.d10_um < self.d50_um < self.d90_um):
                raise ValueError(f"percentiles must satisfy d10_um < d50_um < d90_um, got "
                                 f"{self.d10_um}, {self.d50_um}, {self.d90_um}")
            if self.min_um is None or self.max_um is None:
                raise ValueError("a log-normal PSD needs truncation bounds min_um and max_um (um)")
        else:
            if any(v is not None for v in percentiles + median_form):
                raise ValueError("kind = \"table\" takes no d10_um/d50_um/d90_um/median_um/sigma_ln: remove them")
            if any(v is None for v in table):
                raise ValueError("kind = \"table\" needs table_diameter_um and table_cumulative_fraction")
        if self.min_um is not None and self.max_um is not None and not self.min_um < self.max_um:
            raise ValueError(f"min_um ({self.min_um}) must be smaller than max_um ({self.max_um})")
        self.distribution()  # the PSD classes check the table and the bounds
        return self

    def distribution(self) -> PSD:
        """The SI :mod:`powderbed.psd` distribution (diameters in m)."""
        d_min = (self.min_um or 0.0) * 1e-6
        d_max = self.max_um * 1e-6 if self.max_um is not None else math.inf
        if self.kind == "table":
            return TablePSD.from_table(
                [d * 1e-6 for d in self.table_diameter_um], self.table_cumulative_fraction,
                weighting=self.table_weighting, d_min=d_min, d_max=d_max)
        if self.median_um is not None:
            return LogNormalPSD(median=self.median_um * 1e-6, sigma_ln=self.sigma_ln, d_min=d_min, d_max=d_max)
        return LogNormalPSD.from_percentiles(self.d10_um * 1e-6, self.d50_um * 1e-6, self.d90_um * 1e-6,
                                             d_min=d_min, d_max=d_max)

    def largest_diameter(self) -> float:
        """Largest diameter the PSD can produce (m)."""
        top = self.table_diameter_um[-1] if self.kind == "table" else math.inf
        return min(top, self.max_um if self.max_um is not None else math.inf) * 1e-6

    def smallest_diameter(self) -> float:
        """Smallest diameter the PSD can produce (m)."""
        bottom = self.table_diameter_um[0] if self.kind == "table" else 0.0
        return max(bottom, self.min_um or 0.0) * 1e-6

    def bond_reference_diameter(self) -> float:
        """d_ref of the Bond number (m): untruncated number-mean or median of the distribution."""
        dist = self.distribution()
        if self.bond_reference == "median":
            if isinstance(dist, LogNormalPSD):
                return dist.median
            return float(TablePSD(dist.diameters, dist.cumulative).quantile(0.5))
        if isinstance(dist, LogNormalPSD):
            return dist.number_mean_untruncated
        return dist.raw_moment(1)


class PowderConfig(_Section):
    """[powder]: how much powder and where it starts (SPEC.md 3)."""

    solid_volume_mm3: float = Field(
        0.75, gt=0, le=1e4, description="total solid volume of the powder (mm^3); 0.75 gives ~19 000 particles")
    region_x_mm: Interval = Field(
        (0.5, 2.5), description="initial powder region along x, [start, end] (mm); full width in y")
    region_height_mm: float | None = Field(
        None, gt=0, description="height h of the initial region (mm); unset: chosen from insertion_packing_fraction")
    insertion_packing_fraction: float = Field(
        0.25, gt=0, le=0.35, description="solid fraction of the initial region when h is chosen automatically (-)")
    psd: PSDConfig = Field(default_factory=PSDConfig)


class GeometryConfig(_Section):
    """[geometry]: substrate, blade and periodic width (SPEC.md 2.5, 3)."""

    length_mm: float = Field(
        10.0, gt=0, le=1e3, description="simulated slice length L along x (mm); particles beyond are removed")
    width_mm: float = Field(1.0, gt=0, le=1e3, description="width W along y, periodic (mm)")
    gap_um: float = Field(
        100.0, gt=0, le=1e5, description="tool gap H: height of the blade's bottom edge above the substrate (um)")
    blade_thickness_mm: float = Field(0.5, gt=0, le=1e2, description="blade thickness t_b along x (mm)")
    blade_start_x_mm: float = Field(
        0.0, ge=0, description="initial x of the blade's front face (mm), behind the powder")
    domain_height_mm: float | None = Field(
        None, gt=0, description="top of the simulation box (mm); unset: initial region top + 0.5 mm")
    substrate_cohesion: bool = Field(True, description="JKR and van der Waals between particles and the substrate")
    blade_cohesion: bool = Field(True, description="JKR and van der Waals between particles and the blade")


class PhasesConfig(_Section):
    """[phases]: deposition, spreading (blade from its start to x = L), relaxation (SPEC.md 3)."""

    deposition_s: float = Field(0.2, ge=0, le=1e3, description="settling time under gravity before the blade moves (s)")
    blade_velocity_mm_s: float = Field(10.0, gt=0, le=1e5, description="blade velocity v_T along +x (mm/s)")
    end_time_s: float = Field(
        1.5, gt=0, le=1e4,
        description="end of the relaxation phase, simulated time (s); the blade keeps moving past x = L")


class NumericsConfig(_Section):
    """[numerics]: time step and stability guard (SPEC.md 2.6)."""

    dt_s: float | None = Field(
        None, gt=0, le=1e-3,
        description="time step (s); unset: rayleigh_fraction x Rayleigh time of the smallest particle")
    rayleigh_fraction: float = Field(
        0.2, gt=0, le=1.0, description="default time step as a fraction of the smallest particle's Rayleigh time (-)")
    skin_um: float | None = Field(
        None, gt=0, le=100, description="Verlet-list skin (um); unset: 0.06 x the mean particle diameter")
    threads: int | None = Field(
        None, ge=1, le=1024,
        description="numba threads; unset: one per 500 particles, at most the cores (NUMBA_NUM_THREADS)")
    max_overlap_fraction: float = Field(
        0.25, gt=0, lt=1.0,  # = engine.simulation.DEFAULT_MAX_OVERLAP_FRACTION (kept equal by a test)
        description="stop as unstable when an overlap exceeds this fraction of the smaller radius, beyond the "
                    "pair's adhesive equilibrium (-)")


class OutputConfig(_Section):
    """[output]: what the run writes and how often."""

    log_interval_s: float = Field(
        0.005, gt=0, description="simulated time between rows of log.csv and progress updates (s)")
    snapshot_interval_s: float = Field(
        0.0, ge=0, description="simulated time between snapshots (s); 0: final state only")
    checkpoint_interval_wall_s: float = Field(300.0, gt=0, description="wall-clock time between checkpoints (s)")
    vtk: bool = Field(True, description="also write ParaView .vtu files (final state and snapshots)")
    snapshot_vtk: bool = Field(True, description="with vtk: a .vtu file per snapshot too (false: final state only)")


class PreparationConfig(_Section):
    """[preparation]: bed preparation as practitioners do it."""

    cohesionless_deposition: bool = Field(
        False, description="deposit with gamma = 0, switch cohesion on when the blade starts")


def apply_dotted_updates(data: dict, updates: dict[str, Any]) -> dict:
    """Set dotted keys (``"material.friction"``) in the nested config dict ``data`` in place and
    return it; a value of None removes the key. A part that is a value, not a section, is a
    ConfigError naming the key."""
    for dotted, value in updates.items():
        node = data
        parts = dotted.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"config key '{dotted}': '{part}' is a value, not a section")
            node = child
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    return data


class ScenarioConfig(_Section):
    """A complete blade-spreading run; defaults are the SPEC.md 3 reference setup."""

    seed: int = Field(1, ge=0, lt=2**63, description="random seed: particle sizes and initial positions")
    material: MaterialConfig = Field(default_factory=MaterialConfig)
    powder: PowderConfig = Field(default_factory=PowderConfig)
    geometry: GeometryConfig = Field(default_factory=GeometryConfig)
    phases: PhasesConfig = Field(default_factory=PhasesConfig)
    numerics: NumericsConfig = Field(default_factory=NumericsConfig)
    output: OutputConfig = Field(default_factory=OutputConfig)
    preparation: PreparationConfig = Field(default_factory=PreparationConfig)

    @model_validator(mode="after")
    def _check_consistency(self) -> "ScenarioConfig":
        g, p = self.geometry, self.powder
        d_max_um = self.powder.psd.largest_diameter() * 1e6
        if not d_max_um < g.gap_um:
            raise _KeyError("geometry.gap_um", f"the gap ({g.gap_um} um) must exceed the largest particle diameter "
                            f"({d_max_um:g} um, powder.psd.max_um): allowed > {d_max_um:g}")
        x0, x1 = p.region_x_mm
        if not x0 < x1:
            raise _KeyError("powder.region_x_mm", f"start must be smaller than end, got [{x0}, {x1}]")
        if x0 < g.blade_start_x_mm or x1 > g.length_mm:
            raise _KeyError("powder.region_x_mm", f"[{x0}, {x1}] mm lies outside the substrate in front of the blade: "
                            f"allowed within [geometry.blade_start_x_mm = {g.blade_start_x_mm}, "
                            f"geometry.length_mm = {g.length_mm}]")
        if x1 - x0 < d_max_um * 1e-3:
            raise _KeyError("powder.region_x_mm", f"the region ({x1 - x0:g} mm long) must be longer than the "
                            f"largest particle ({d_max_um * 1e-3:g} mm)")
        if g.width_mm < 2e-3 * d_max_um:
            raise _KeyError("geometry.width_mm", f"the periodic width ({g.width_mm:g} mm) must hold two of the largest "
                            f"particles: allowed >= {2e-3 * d_max_um:g}")
        if not g.blade_start_x_mm < g.length_mm:
            raise _KeyError("geometry.blade_start_x_mm", f"must be smaller than geometry.length_mm = {g.length_mm}")
        if p.region_height_mm is not None:
            needed = p.solid_volume_mm3 / (0.35 * (x1 - x0) * g.width_mm) + d_max_um * 1e-3
            if p.region_height_mm < needed:
                raise _KeyError("powder.region_height_mm", f"{p.region_height_mm} mm cannot hold "
                                f"{p.solid_volume_mm3} mm^3 of powder without overlap: allowed >= {needed:.3g} mm")
        top = self.region_height_m() * 1e3
        if g.domain_height_mm is not None and g.domain_height_mm < top:
            raise _KeyError("geometry.domain_height_mm", f"must reach the top of the initial powder region: "
                            f"allowed >= {top:.3g} mm")
        if not self.spreading_end_s() <= self.phases.end_time_s:
            raise _KeyError("phases.end_time_s", f"{self.phases.end_time_s} s ends before the blade reaches x = L "
                            f"(deposition + spreading = {self.spreading_end_s():g} s): allowed >= "
                            f"{self.spreading_end_s():g}")
        from powderbed.engine.laws import largest_stable_time_step
        r_min = 0.5 * self.powder.psd.smallest_diameter()
        limit = largest_stable_time_step(self.material.to_material(), r_min, self.numerics.max_overlap_fraction)
        if self.numerics.dt_s is not None and self.numerics.dt_s > limit:
            raise _KeyError("numerics.dt_s", f"{self.numerics.dt_s} s is too large to integrate the contacts of "
                            f"the smallest particle stably (docs/engine.md); allowed <= {limit:.3g} s")
        if self.numerics.dt_s is None and self.default_time_step() > limit:
            raise _KeyError("numerics.rayleigh_fraction", f"{self.numerics.rayleigh_fraction} gives dt = "
                            f"{self.default_time_step():.3g} s, too large to integrate the contacts of the smallest "
                            f"particle stably; allowed <= {limit / (self.default_time_step() / self.numerics.rayleigh_fraction):.3g}")
        return self

    # ---- derived SI quantities ------------------------------------------
    def spreading_end_s(self) -> float:
        """Simulated time at which the blade's front face reaches x = L (s)."""
        g = self.geometry
        return self.phases.deposition_s + (g.length_mm - g.blade_start_x_mm) / self.phases.blade_velocity_mm_s

    def region_height_m(self) -> float:
        """Height h of the initial powder region (m)."""
        p, g = self.powder, self.geometry
        if p.region_height_mm is not None:
            return p.region_height_mm * 1e-3
        area_mm2 = (p.region_x_mm[1] - p.region_x_mm[0]) * g.width_mm
        return (p.solid_volume_mm3 / (p.insertion_packing_fraction * area_mm2)) * 1e-3 + p.psd.largest_diameter()

    def domain_height_m(self) -> float:
        """Top of the simulation box (m)."""
        if self.geometry.domain_height_mm is not None:
            return self.geometry.domain_height_mm * 1e-3
        return self.region_height_m() + 0.5e-3

    def bond_number(self, surface_energy_mJ_m2: float | None = None, reference_diameter_m: float | None = None) -> float:
        """Bo = 36 gamma / (rho_p d_ref^2 g) (-) with this config's density and gravity (inf without gravity).

        ``surface_energy_mJ_m2`` defaults to the config's gamma, ``reference_diameter_m`` to
        the PSD's d_ref (powder.psd.bond_reference).
        """
        gamma = self.material.surface_energy_mJ_m2 if surface_energy_mJ_m2 is None else surface_energy_mJ_m2
        d_ref = self.powder.psd.bond_reference_diameter() if reference_diameter_m is None else reference_diameter_m
        g = self.material.gravity_m_s2
        return bond_number(gamma * 1e-3, d_ref, self.material.density_kg_m3, g) if g > 0 else math.inf

    def surface_energy_for_bond_number(self, bond: float, reference_diameter_m: float | None = None) -> float:
        """The gamma (mJ/m^2) that gives Bond number ``bond``: the inverse of :meth:`bond_number`."""
        d_ref = self.powder.psd.bond_reference_diameter() if reference_diameter_m is None else reference_diameter_m
        return bond / self.bond_number(1.0, d_ref) if bond else 0.0

    def default_time_step(self) -> float:
        """rayleigh_fraction x Rayleigh time of the smallest particle the PSD allows (s)."""
        r_min = 0.5 * self.powder.psd.smallest_diameter()
        return self.numerics.rayleigh_fraction * self.material.to_material().rayleigh_time(r_min)

    # ---- copies and serialisation ----------------------------------------
    def with_updates(self, updates: dict[str, Any], source: str = "updates") -> "ScenarioConfig":
        """Validated copy with dotted keys replaced, e.g. ``{"material.surface_energy_mJ_m2": 0.25}``.

        A value of None removes the key (back to its default, or unset for optional keys).
        """
        data = self.to_dict()
        apply_dotted_updates(data, updates)
        return config_from_dict(data, source=source)

    def to_dict(self) -> dict:
        """Nested dict exactly as in the TOML (units in the keys; unset keys left out)."""
        return self.model_dump(mode="json", exclude_none=True)

    def to_toml(self) -> str:
        """Complete TOML with a comment (meaning and unit) on every key; load_config reads it back equal."""
        lines = ["# powderbed spreading scenario (SPEC.md 3). Units are in the key names.",
                 "# Keys shown commented out are unset and take the behaviour described.", ""]
        _emit_section(self, [], lines)
        return "\n".join(lines).rstrip() + "\n"


class _KeyError(ValueError):
    """Internal: a cross-field problem attributed to one dotted key."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def _emit_section(model: BaseModel, path: list[str], lines: list[str]) -> None:
    fields = type(model).model_fields
    sections = []
    if path:
        doc = (type(model).__doc__ or "").strip().split("\n\n")[0].split("]: ", 1)[-1]
        lines.append(f"[{'.'.join(path)}]")
        if doc:
            lines.append("# " + " ".join(doc.split()))
    for name, info in fields.items():
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            sections.append((name, value))
            continue
        description = info.description or ""
        if value is None:
            lines.append(f"# {name} = (unset)  # {description}")
        else:
            if isinstance(value, tuple):
                value = list(value)
            lines.append(f"{name} = {_toml_value(value)}  # {description}")
    lines.append("")
    for name, sub in sections:
        _emit_section(sub, path + [name], lines)


def _dotted_keys(model: type[BaseModel], prefix: str = "") -> list[str]:
    keys = []
    for name, field in model.model_fields.items():
        if isinstance(field.annotation, type) and issubclass(field.annotation, BaseModel):
            keys += _dotted_keys(field.annotation, prefix + name + ".")
        else:
            keys.append(prefix + name)
    return keys


_ALL_DOTTED_KEYS = _dotted_keys(ScenarioConfig)


def scenario_keys() -> tuple[str, ...]:
    """Every dotted key of a scenario config that holds a value (not a section), e.g. "material.friction"."""
    return tuple(_ALL_DOTTED_KEYS)


def config_from_dict(data: dict, source: str = "config") -> ScenarioConfig:
    """Validate a nested dict (as read from TOML); raise ConfigError naming the offending key."""
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, f"invalid config ({source})", ScenarioConfig,
                                                  cross_field_keys=tuple(_ALL_DOTTED_KEYS))) from None
    except (TypeError, ValueError, ArithmeticError) as exc:  # a check that met values it cannot compare
        raise ConfigError(f"invalid config ({source}): {exc}") from None


# ---- presets ----------------------------------------------------------------
#: dotted-key overrides of the defaults (the defaults are the SPEC.md 3 reference setup)
PRESETS: dict[str, dict[str, Any]] = {
    "reference": {},
    # the reference slice at a quarter of its width (same powder per area, about 4700 particles): a
    # layer takes 1-1.6 h on one core, so the 14 layers of a full cohesion study run overnight on
    # 2 cores; its width convergence against W = 0.5 mm is in docs/validation.md
    "medium": {
        "geometry.width_mm": 0.25,
        "powder.solid_volume_mm3": 0.1875,
    },
    # the reference slice at half its width (same powder per area, about 9400 particles): its layer
    # equals the full width's in every statistic of the amount of layer at gamma = 0 and 0.5 mJ/m^2
    # (docs/validation.md, "Width convergence"), at half the full width's cost: 40 min per cohesive
    # layer on 2 threads
    "half_width": {
        "geometry.width_mm": 0.5,
        "powder.solid_volume_mm3": 0.375,
    },
    "quick": {
        "geometry.length_mm": 2.0,
        "geometry.width_mm": 0.2,
        "powder.region_x_mm": [0.3, 0.8],
        "powder.solid_volume_mm3": 0.0375,
        # the blade starts early: while the heap settles, powder runs off both ends of the short
        # slice (deposition 0.01 / 0.03 / 0.1 s: phi_mean 0.37 / 0.32 / 0.13, docs/validation.md)
        "phases.deposition_s": 0.01,
        "phases.end_time_s": 0.28,
        "output.log_interval_s": 0.002,
    },
}


def preset(name: str) -> ScenarioConfig:
    """The named preset: ``reference`` (SPEC.md 3 as is), ``half_width`` (the reference at W = 0.5 mm),
    ``medium`` (the reference at W = 0.25 mm) or ``quick`` (same physics and phases, small)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}'; available presets: {', '.join(PRESETS)}")
    return ScenarioConfig().with_updates(PRESETS[name])


#: top-level key of a config file naming the preset its other keys change
BASE_KEY = "base"


def _has_values(data: dict) -> bool:
    return any(_has_values(v) if isinstance(v, dict) else True for v in data.values())


def _merge(base: dict, changes: dict) -> dict:
    """``base`` with ``changes`` applied key by key; a section that sets ``kind`` (powder.psd) replaces
    the base's section, whose keys belong to its own kind."""
    out = dict(base)
    for key, value in changes.items():
        merge = isinstance(value, dict) and isinstance(out.get(key), dict) and "kind" not in value
        out[key] = _merge(out[key], value) if merge else value
    return out


def _missing_keys(model: type[BaseModel], data: dict, prefix: str = "") -> list[str]:
    """Dotted keys with a default (not an optional, unset one) that ``data`` leaves out."""
    missing = []
    for name, field in model.model_fields.items():
        annotation = field.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            sub = data.get(name)
            missing += _missing_keys(annotation, sub if isinstance(sub, dict) else {}, prefix + name + ".")
        elif name not in data and field.default is not None:
            missing.append(prefix + name)
    return missing


def config_from_document(data: dict, source: str = "config") -> ScenarioConfig:
    """Validate a parsed TOML document: a complete config, or ``base = "<preset>"`` plus the keys it changes.

    A document without ``base`` must give every key (as ``powderbed config show`` writes
    them); one that leaves keys out is refused rather than filled in from the reference
    setup, which would silently start the full SPEC.md 3 run (about 19 000 particles, hours).
    """
    data = dict(data)
    base = data.pop(BASE_KEY, None)
    if base is None:
        if not _has_values(data):
            raise ConfigError(
                f"invalid config ({source}): it sets no value, so it would start the full reference run "
                f"(SPEC.md 3, about 19 000 particles, hours): name a starting point with "
                f'base = "quick" or base = "reference" (then the keys to change), or write a complete config '
                f"with `powderbed config show --preset quick`")
        cfg = config_from_dict(data, source=source)
        missing = _missing_keys(ScenarioConfig, data)
        if missing:
            raise ConfigError(
                f"invalid config ({source}): it names no base and leaves out {len(missing)} key(s) "
                f"({', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''}): add "
                f'base = "reference" (SPEC.md 3, about 19 000 particles, hours) or base = "quick" at the top to take '
                f"the others from that preset, or write a complete config with `powderbed config show`")
        return cfg
    if not isinstance(base, str) or base not in PRESETS:
        raise ConfigError(f"invalid config ({source}): '{BASE_KEY}' must name a preset, one of "
                          f"{', '.join(repr(p) for p in PRESETS)} (got {base!r})")
    return config_from_dict(_merge(preset(base).to_dict(), data), source=source)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of the TOML
    except UnicodeDecodeError as exc:
        raise ConfigError(f"invalid config ({path}): not a text file (byte {exc.start} is not UTF-8); "
                          "a config is a TOML text file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror or exc}") from None


def load_config(path_or_preset: str | Path) -> ScenarioConfig:
    """Read and validate a TOML config file (see :func:`config_from_document`), or return a preset given its name."""
    path = Path(path_or_preset)
    if path.exists() and not path.is_dir():
        text = _read_text(path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"invalid config ({path}): not valid TOML: {exc}") from None
        return config_from_document(data, source=str(path))
    if str(path_or_preset) in PRESETS:
        return preset(str(path_or_preset))
    if path.is_dir():
        raise ConfigError(f"config '{path}' is a directory: give a TOML file or a preset ({', '.join(PRESETS)})")
    raise ConfigError(f"config '{path_or_preset}' is neither an existing file nor a preset "
                      f"({', '.join(PRESETS)})")
