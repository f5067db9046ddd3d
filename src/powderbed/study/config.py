"""The study configuration: which scenario, which cohesion sweep, which analysis (SPEC.md 3, 5).

A study TOML names a base scenario (a preset or a scenario config file, plus
dotted-key overrides), the sweep over the surface energy gamma (in mJ/m^2, or as
Bond numbers converted with the reference diameter d_ref), the seeds repeated at
every value, the layer-analysis options and how many layers run at once::

    [base]
    preset = "quick"                          # or: config = "my_run.toml" (relative to this file)
    overrides = { "seed" = 3 }                # dotted scenario keys, applied to every layer

    [sweep]
    surface_energy_mJ_m2 = [0.0, 0.25, 0.5]   # or: bond_numbers = [0, 136, 272]
    seeds = [1]                               # or: repetitions = 3
    more_seeds = { at = [0.0, 0.5], seeds = [2] }  # optional: further seeds at some values
    # reference_diameter_um = 39.1            # d_ref of Bo; default: the PSD's number-mean
    [sweep.keys]                              # optional: other scenario keys swept too
    "material.rolling_friction" = [0.0, 0.1]  # grid: gamma x each key's values x seeds

    [analysis]                                # AnalysisOptions fields (SPEC 4 defaults)
    strip_length_mm = 1.0

    [execution]
    workers = 2                               # default: as many layers as fit the cores
    threads_per_layer = 1                     # default: cores // workers
    engine = "native"                         # or "lammps" (docs/lammps.md)
    # ranks = 1                               # MPI ranks per layer (lammps); default cores // workers

:func:`load_study` validates the file and :func:`plan_study` resolves it into
one :class:`LayerSpec` per grid point (gamma, the values of the swept keys, seed), each
with its complete scenario config. A layer's name is ``g<gamma>_s<seed>``, with one
``<tag><value>`` part per swept key between them (``g0_mur0.1_s1``; tags: :data:`SWEEP_TAGS`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from powderbed.errors import format_validation_error

if TYPE_CHECKING:
    from powderbed.analysis.layer import AnalysisOptions
    from powderbed.config import ScenarioConfig

#: packaged study run by ``powderbed study --quick`` (the README's main job)
QUICK_STUDY = "study_quick.toml"


class StudyConfigError(ValueError):
    """A study file that cannot be used; the message names the file, the key and the fix."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class BaseScenario(_Strict):
    """The scenario every layer starts from: a preset name or a config file, plus overrides."""

    preset: str | None = Field(None, description="scenario preset name, e.g. 'quick' or 'reference'")
    config: str | None = Field(None, description="scenario TOML path, relative to the study file")
    overrides: dict[str, Any] = Field(default_factory=dict, description="dotted scenario keys -> values")

    @model_validator(mode="after")
    def _one_source(self) -> "BaseScenario":
        if (self.preset is None) == (self.config is None):
            raise ValueError("give exactly one of base.preset (e.g. \"quick\") or base.config (a scenario TOML path)")
        for key in ("material.surface_energy_mJ_m2", "seed"):
            if key in self.overrides:
                raise ValueError(f"base.overrides must not set {key!r}: the sweep sets it for every layer")
        return self


#: scenario keys the sweep itself sets for every layer (gamma, seed), and one the study sets per layer
_SET_BY_THE_STUDY = {
    "material.surface_energy_mJ_m2": "it is the sweep's gamma: give sweep.surface_energy_mJ_m2 or sweep.bond_numbers",
    "seed": "the sweep sets it: give sweep.seeds or sweep.repetitions",
    "numerics.threads": "the study sets the threads per layer: give execution.threads_per_layer",
}

#: short tags of swept scenario keys in layer names (``g0_mur0.1_s1``); other keys use their last part
SWEEP_TAGS = {
    "material.rolling_friction": "mur",
    "material.friction": "mu",
    "material.twisting_resistance": "twist",
    "material.density_kg_m3": "rho",
    "material.youngs_modulus_MPa": "E",
    "material.poisson_ratio": "nu",
    "material.normal_dissipation_s": "An",
    "material.gravity_m_s2": "grav",
    "material.vdw_max_distance_um": "dmax",
    "geometry.gap_um": "gap",
    "geometry.blade_thickness_mm": "blade",
    "phases.blade_velocity_mm_s": "vb",
    "powder.solid_volume_mm3": "vol",
}


def sweep_tag(key: str) -> str:
    """The short name of a swept scenario key in layer names: SWEEP_TAGS, else its last part, sanitised."""
    return SWEEP_TAGS.get(key) or re.sub(r"[^A-Za-z0-9]+", "-", key.rsplit(".", 1)[-1]).strip("-")


def _value_text(value: Any) -> str:
    """A swept value in a layer name: 0.1, 3, on/off, a list joined by '-'; safe as a directory name."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "-".join(_value_text(v) for v in value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", str(value)).strip("-")


def _same_sweep_value(a: float, b: float) -> bool:
    """A value of ``sweep.more_seeds.at`` names this value of the sweep (equal to round-off)."""
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def _same_value(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True) or (
        isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool)
        and not isinstance(b, bool) and a == b)


class MoreSeeds(_Strict):
    """Further seeds at some of the sweep's values: the seed-to-seed scatter where it matters, without
    repeating every value."""

    at: list[float] = Field(description="values of the sweep (its unit: gamma in mJ/m^2 or Bo) that get more seeds")
    seeds: list[int] = Field(description="the further seeds run at those values")


class Sweep(_Strict):
    """The cohesion values, other swept scenario keys, and the seeds repeated at each grid point."""

    surface_energy_mJ_m2: list[float] | None = Field(None, description="surface energies gamma (mJ/m^2)")
    bond_numbers: list[float] | None = Field(None, description="Bond numbers Bo (-), converted with d_ref")
    seeds: list[int] | None = Field(None, description="seeds run at every value")
    repetitions: int | None = Field(None, description="number of seeds per value: base seed, base seed + 1, ...")
    reference_diameter_um: float | None = Field(None, description="d_ref of Bo (um); default PSD number-mean")
    more_seeds: MoreSeeds | None = Field(None, description="further seeds at some of the values")
    keys: dict[str, list[Any]] = Field(default_factory=dict,
                                       description="other dotted scenario keys -> the values swept at every gamma")

    @model_validator(mode="after")
    def _consistent(self) -> "Sweep":
        if (self.surface_energy_mJ_m2 is None) == (self.bond_numbers is None):
            raise ValueError("give exactly one of sweep.surface_energy_mJ_m2 (mJ/m^2) or sweep.bond_numbers")
        key = "surface_energy_mJ_m2" if self.bond_numbers is None else "bond_numbers"
        values = getattr(self, key)
        if not values:
            raise ValueError(f"sweep.{key} is empty: list at least one value, e.g. [0.0, 0.25, 0.5]")
        bad = [v for v in values if not (math.isfinite(v) and v >= 0)]
        if bad:
            raise ValueError(f"sweep.{key} must hold finite values >= 0, got {bad}")
        if len(set(values)) != len(values):
            raise ValueError(f"sweep.{key} lists a value twice: {values}")
        if self.seeds is not None and self.repetitions is not None:
            raise ValueError("give at most one of sweep.seeds (a list) or sweep.repetitions (a count)")
        if self.seeds is not None:
            if not self.seeds:
                raise ValueError("sweep.seeds is empty: list at least one seed or leave it out")
            if len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
                raise ValueError(f"sweep.seeds must be distinct integers >= 0, got {self.seeds}")
        if self.repetitions is not None and self.repetitions < 1:
            raise ValueError(f"sweep.repetitions must be >= 1, got {self.repetitions}")
        if self.reference_diameter_um is not None and not (
            math.isfinite(self.reference_diameter_um) and self.reference_diameter_um > 0
        ):
            raise ValueError(f"sweep.reference_diameter_um must be > 0 (um), got {self.reference_diameter_um}")
        self._check_keys()
        self._check_more_seeds(key, values)
        return self

    def _check_more_seeds(self, key: str, values: list[float]) -> None:
        """``more_seeds.at`` lists values of the sweep; its seeds are new ones."""
        more = self.more_seeds
        if more is None:
            return
        if not more.at or not more.seeds:
            raise ValueError("sweep.more_seeds needs a non-empty 'at' (values of sweep."
                             f"{key}) and a non-empty 'seeds', e.g. at = [{values[0]}], seeds = [2]")
        missing = [v for v in more.at if not any(_same_sweep_value(v, w) for w in values)]
        if missing:
            raise ValueError(f"sweep.more_seeds.at lists {missing}, which sweep.{key} does not hold ({values}): "
                             "give values of the sweep")
        if len(set(more.seeds)) != len(more.seeds) or min(more.seeds) < 0:
            raise ValueError(f"sweep.more_seeds.seeds must be distinct integers >= 0, got {more.seeds}")
        # that they differ from the seeds run at every value is checked in plan_study, which knows those

    def _check_keys(self) -> None:
        """Swept keys: real scenario keys the sweep does not set already, each with distinct values."""
        import difflib

        from powderbed.config import scenario_keys

        known = scenario_keys()
        for key, values in self.keys.items():
            if key in _SET_BY_THE_STUDY:
                raise ValueError(f"sweep.keys must not sweep {key!r}: {_SET_BY_THE_STUDY[key]}")
            if key not in known:
                hint = difflib.get_close_matches(key, known, n=1)
                raise ValueError(f"sweep.keys: {key!r} is not a scenario key"
                                 + (f" (did you mean {hint[0]!r}?)" if hint else "")
                                 + "; keys are dotted as in a scenario TOML, e.g. \"material.rolling_friction\" "
                                 "(powderbed config show lists them)")
            if not values:
                raise ValueError(f"sweep.keys: {key!r} lists no values: give at least one, e.g. [0.0, 0.1]")
            twice = [b for i, b in enumerate(values) if any(_same_value(a, b) for a in values[:i])]
            if twice:
                raise ValueError(f"sweep.keys: {key!r} lists a value twice ({twice[0]!r}): {values}")
        tags = [sweep_tag(key) for key in self.keys]
        clash = sorted({tag for tag in tags if tags.count(tag) > 1})
        if clash:
            keys = [key for key in self.keys if sweep_tag(key) in clash]
            raise ValueError(f"sweep.keys: {', '.join(keys)} share the layer-name tag {clash[0]!r}: "
                             "sweep one of them, or set the other in base.overrides")


#: simulation engines a study can run its layers on
ENGINES = ("native", "lammps")


class Execution(_Strict):
    """How many layers run at once on this machine, the engine, and the threads or MPI ranks of each."""

    workers: int | None = Field(None, ge=1, description="layers run at once; default: as many as fit the cores")
    threads_per_layer: int | None = Field(None, ge=1, description="numba threads per layer; default cores // workers")
    engine: Literal["native", "lammps"] = Field("native", description="engine of every layer (docs/lammps.md)")
    ranks: int | None = Field(None, ge=1, strict=True,
                              description="MPI ranks per layer (engine = lammps); default cores // workers")

    @model_validator(mode="after")
    def _per_layer_count_of_the_engine(self) -> "Execution":
        if self.engine == "native" and self.ranks is not None:
            raise ValueError('execution.ranks sets the MPI ranks of the LAMMPS engine: add engine = "lammps" '
                             "or remove ranks (the native engine uses threads_per_layer)")
        if self.engine == "lammps" and self.threads_per_layer is not None:
            raise ValueError("execution.threads_per_layer sets the numba threads of the native engine: a LAMMPS "
                             "layer runs on execution.ranks MPI ranks, give ranks instead")
        return self


class StudyConfig(_Strict):
    """A whole study file."""

    title: str = Field("powderbed cohesion study", description="heading of the report")
    base: BaseScenario
    sweep: Sweep
    analysis: dict[str, Any] = Field(default_factory=dict, description="AnalysisOptions fields")
    execution: Execution = Field(default_factory=Execution)


@dataclass(frozen=True)
class LayerSpec:
    """One layer of the study: one surface energy, one value of each swept key, one seed.

    Attributes:
        name: directory name under STUDY_DIR/layers.
        gamma_mJ_m2: surface energy (mJ/m^2).
        bond_number: Bo = 36 gamma / (rho_p d_ref^2 g) (-).
        seed: the scenario seed.
        scenario: the complete, validated scenario config of this layer.
        engine: the simulation engine, "native" or "lammps".
        swept: the value of each key of ``sweep.keys`` at this layer (dotted key -> value; empty without).
    """

    name: str
    gamma_mJ_m2: float
    bond_number: float
    seed: int
    scenario: ScenarioConfig
    engine: str = "native"
    swept: dict[str, Any] = field(default_factory=dict)

    @property
    def simulation_hash(self) -> str:
        """SHA-256 of the layer's scenario config and engine: equal hashes mean the same simulation.

        A native layer's hash is that of its scenario config alone (as before engines were
        selectable), so study directories made earlier stay valid.
        """
        data = self.scenario.to_dict()
        if self.engine != "native":
            data = {"engine": self.engine, "scenario": data}
        return _digest(data)


@dataclass(frozen=True)
class StudyPlan:
    """A resolved study: the layers to run and everything the report states about them.

    Attributes:
        study: the validated study file.
        source_text: the study file as written (shown in the report).
        base_scenario: the base scenario config (overrides applied, gamma and seed not yet).
        reference_diameter_m: d_ref of the Bond numbers (m).
        density_kg_m3: particle density used in Bo (kg/m^3).
        analysis_options: the layer-analysis options (an ``AnalysisOptions``).
        layers: one spec per grid point: gamma ascending, then the swept keys' values (in the order
            of the file, the last key fastest), then seed.
    """

    study: StudyConfig
    source_text: str
    base_scenario: ScenarioConfig
    reference_diameter_m: float
    density_kg_m3: float
    analysis_options: AnalysisOptions
    layers: list[LayerSpec] = field(default_factory=list)

    @property
    def analysis_hash(self) -> str:
        """SHA-256 of the analysis options: equal hashes mean the same analysis."""
        return _digest(options_dict(self.analysis_options))

    @property
    def swept_keys(self) -> dict[str, list]:
        """The other scenario keys the study sweeps and their values (``sweep.keys``; empty without)."""
        return {key: list(values) for key, values in self.study.sweep.keys.items()}

    @property
    def engine(self) -> str:
        """The simulation engine of every layer, "native" or "lammps"."""
        return self.study.execution.engine

    def with_engine(self, engine: str) -> "StudyPlan":
        """The same study on another engine (``powderbed study --engine``).

        The per-layer count of the other engine (threads_per_layer for native, ranks for
        lammps) is dropped; the study's hashes change with the engine.
        """
        if engine not in ENGINES:
            raise StudyConfigError(f"unknown engine {engine!r}: choose one of {', '.join(ENGINES)}")
        execution = self.study.execution
        dropped = "threads_per_layer" if engine == "lammps" else "ranks"
        execution = execution.model_copy(update={"engine": engine, dropped: None})
        study = self.study.model_copy(update={"execution": execution})
        return replace(self, study=study, layers=[replace(layer, engine=engine) for layer in self.layers])


def _digest(data: dict) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def options_dict(options: AnalysisOptions) -> dict:
    """The analysis options (an ``AnalysisOptions``) as a plain JSON-able dict."""
    return options.model_dump(mode="json")


def parse_study(text: str, source: str = "<study>") -> StudyConfig:
    """Validate a study TOML text; raises StudyConfigError naming ``source`` and the key."""
    if not text.strip():
        raise StudyConfigError(f"{source}: the study file is empty; it needs [base] and [sweep] (see docs/study.md)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyConfigError(f"{source}: not valid TOML: {exc}") from None
    try:
        return StudyConfig.model_validate(data)
    except ValidationError as exc:
        raise StudyConfigError(format_validation_error(exc, source, StudyConfig)) from None


def quick_study_text() -> str:
    """Text of the packaged quick study (quick preset, gamma 0, 0.25, 0.5 mJ/m^2, one seed)."""
    return resources.files("powderbed").joinpath("presets", QUICK_STUDY).read_text()


def load_study(path: str | os.PathLike | None) -> StudyPlan:
    """Read, validate and resolve a study file (``None``: the packaged quick study)."""
    if path is None:
        return plan_study(parse_study(quick_study_text(), QUICK_STUDY), quick_study_text(), QUICK_STUDY, Path.cwd())
    path = Path(path)
    if not path.exists():
        raise StudyConfigError(f"study file {path} does not exist: give the path of a study TOML (see docs/study.md)")
    if path.is_dir():
        raise StudyConfigError(f"study file {path} is a directory: give the path of a study TOML (see docs/study.md)")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of the TOML
    except UnicodeDecodeError as exc:
        raise StudyConfigError(f"{path}: not a text file (byte {exc.start} is not UTF-8); a study file is TOML "
                               "text (see docs/study.md)") from None
    except OSError as exc:
        raise StudyConfigError(f"cannot read study file {path}: {exc.strerror or exc}") from None
    return plan_study(parse_study(text, str(path)), text, str(path), path.resolve().parent)


#: snapshots a study takes of each layer by default (over the whole run; every 0.1 s of the 1.5 s reference)
STUDY_SNAPSHOTS = 15


def snapshot_interval_s(scenario: ScenarioConfig) -> float:
    """The study's default snapshot interval (s): the run's end time / STUDY_SNAPSHOTS."""
    return round(scenario.phases.end_time_s / STUDY_SNAPSHOTS, 12)


def _scenario_reference_diameter(scenario: ScenarioConfig) -> float:
    """Default d_ref: the scenario PSD's choice (powder.psd.bond_reference, number-mean by default) (m)."""
    return scenario.powder.psd.bond_reference_diameter()


def _layer_name(gamma_mJ_m2: float, seed: int, swept: dict[str, Any] | None = None) -> str:
    """``g<gamma>_s<seed>``, with ``_<tag><value>`` of each swept key before the seed (``g0_mur0.1_s1``)."""
    keys = "".join(f"_{sweep_tag(key)}{_value_text(value)}" for key, value in (swept or {}).items())
    return f"g{gamma_mJ_m2:.6g}{keys}_s{seed}"


def _assignment(swept: dict[str, Any]) -> str:
    return ", ".join(f"{key} = {value!r}" for key, value in swept.items())


def plan_study(study: StudyConfig, source_text: str, source: str, base_dir: Path) -> StudyPlan:
    """Resolve a validated study into its layers (every scenario config validated now, before any run).

    Args:
        study: the validated study file.
        source_text: the file's text, kept for the report.
        source: the file's name, used in error messages.
        base_dir: directory that a relative ``base.config`` path is taken from.
    """
    from powderbed.analysis.defaults import scenario_defaults
    from powderbed.analysis.layer import AnalysisOptions
    from powderbed.config import load_config, preset

    try:
        if study.base.preset is not None:
            base = preset(study.base.preset)
        else:
            config_path = Path(study.base.config)
            if not config_path.is_absolute():
                config_path = base_dir / config_path
            base = load_config(config_path)
    except (ValueError, OSError) as exc:
        key = "base.preset" if study.base.preset is not None else "base.config"
        raise StudyConfigError(f"{source}: {key}: {exc}") from None
    if study.base.overrides:
        try:
            base = base.with_updates(dict(study.base.overrides))
        except ValueError as exc:
            raise StudyConfigError(f"{source}: base.overrides: {exc}") from None
    swept_keys = study.sweep.keys
    both = [key for key in swept_keys if key in study.base.overrides]
    if both:
        raise StudyConfigError(f"{source}: {both[0]!r} is in base.overrides and in sweep.keys: the sweep sets it "
                               "for every layer, remove it from base.overrides")
    for key, values in swept_keys.items():
        for value in values:
            try:
                base.with_updates({key: value}, source="sweep.keys")
            except ValueError as exc:
                reason = str(exc).removeprefix("invalid config (sweep.keys): ")
                raise StudyConfigError(f"{source}: sweep.keys: {key} = {value!r} is not a valid value: "
                                       f"{reason}") from None
    if base.output.snapshot_interval_s == 0:
        # the layer-formation figures need the layer's history: coarse snapshots, no .vtu files for them
        base = base.with_updates({"output.snapshot_interval_s": snapshot_interval_s(base),
                                  "output.snapshot_vtk": False})

    try:
        options = AnalysisOptions(**{**scenario_defaults(base), **study.analysis})
    except ValidationError as exc:
        raise StudyConfigError(format_validation_error(exc, source, AnalysisOptions,
                                                       prefix="analysis.")) from None
    except (TypeError, ValueError) as exc:
        raise StudyConfigError(f"{source}: analysis: {exc}") from None

    sweep = study.sweep
    d_ref = (sweep.reference_diameter_um * 1e-6 if sweep.reference_diameter_um is not None
             else _scenario_reference_diameter(base))
    density = base.material.density_kg_m3
    if sweep.surface_energy_mJ_m2 is not None:
        gammas = list(sweep.surface_energy_mJ_m2)
    else:
        if not base.material.gravity_m_s2 > 0:
            raise StudyConfigError(f"{source}: sweep.bond_numbers needs gravity (material.gravity_m_s2 > 0 in the base "
                                   "scenario): give sweep.surface_energy_mJ_m2 instead")
        gammas = [base.surface_energy_for_bond_number(bo, d_ref) for bo in sweep.bond_numbers]
    if sweep.seeds is not None:
        seeds = list(sweep.seeds)
    else:
        seeds = [base.seed + k for k in range(sweep.repetitions or 1)]
    more = sweep.more_seeds
    if more is not None and set(more.seeds) & set(seeds):
        raise StudyConfigError(f"{source}: sweep.more_seeds.seeds repeats {sorted(set(more.seeds) & set(seeds))} "
                               f"of the seeds run at every value ({seeds}): give other seeds")
    given = sweep.surface_energy_mJ_m2 if sweep.surface_energy_mJ_m2 is not None else sweep.bond_numbers
    more_at = {g for g, v in zip(gammas, given) if more is not None and any(_same_sweep_value(v, w) for w in more.at)}

    combinations = [dict(zip(swept_keys, values)) for values in itertools.product(*swept_keys.values())]
    layers = []
    for gamma in sorted(gammas):
        for swept in combinations:
            for seed in seeds + (list(more.seeds) if gamma in more_at else []):
                point = f"gamma = {gamma} mJ/m^2, " + (f"{_assignment(swept)}, " if swept else "") + f"seed {seed}"
                try:
                    scenario = base.with_updates({**swept, "material.surface_energy_mJ_m2": gamma, "seed": seed})
                except ValueError as exc:
                    raise StudyConfigError(f"{source}: sweep ({point}): {exc}") from None
                layers.append(LayerSpec(
                    name=_layer_name(gamma, seed, swept), gamma_mJ_m2=gamma,
                    bond_number=scenario.bond_number(reference_diameter_m=d_ref), seed=seed, scenario=scenario,
                    engine=study.execution.engine, swept=swept,
                ))
    names = [layer.name for layer in layers]
    if len(set(names)) != len(names):
        raise StudyConfigError(f"{source}: sweep: two values give the same layer name ({names}); "
                               "space the values further apart")
    return StudyPlan(study=study, source_text=source_text, base_scenario=base, reference_diameter_m=d_ref,
                     density_kg_m3=density, analysis_options=options, layers=layers)
