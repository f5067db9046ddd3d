"""Config fuzzing: any TOML document gives a validated config or a ConfigError, never another exception."""

import math
import tempfile
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from powderbed.config import PRESETS, ConfigError, ScenarioConfig, load_config, preset

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _keys(model, prefix=""):
    sections, leaves = {}, []
    for name, field in model.model_fields.items():
        annotation = field.annotation
        if isinstance(annotation, type) and hasattr(annotation, "model_fields"):
            sections[name] = annotation
        else:
            leaves.append(name)
    return sections, leaves


#: values of every TOML type, including the awkward ones (NaN, infinities, huge and tiny numbers)
scalars = st.one_of(
    st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3), st.text(max_size=8), st.sampled_from(["lognormal", "table", "number", "volume",
                                                                 "median", "number_mean", *PRESETS]),
)
#: values near the valid ones, where the cross-field checks decide
plausible = st.one_of(st.floats(0, 120), st.integers(0, 100), st.booleans(),
                      st.lists(st.floats(0, 3), min_size=2, max_size=2))
values = st.one_of(plausible, plausible, scalars, st.lists(scalars, max_size=4), st.lists(st.floats(0, 200), max_size=4))


def _section(model):
    sections, leaves = _keys(model)
    known = st.dictionaries(st.sampled_from(leaves), values, max_size=2) if leaves else st.just({})
    unknown = st.one_of(st.just({}), st.just({}), st.just({}),
                        st.dictionaries(st.text(min_size=1, max_size=6), values, max_size=1))
    children = {name: st.deferred(lambda sub=sub: _section(sub)) for name, sub in sections.items()}
    nested = st.fixed_dictionaries({}, optional=children) if children else st.just({})
    return st.builds(lambda a, b, c: {**b, **a, **c}, known, unknown, nested)


documents = st.builds(
    lambda body, base: {**body, **({"base": base} if base is not None else {})},
    _section(ScenarioConfig),
    st.sampled_from(["quick", None, "reference", "quick", "reference", "quick", None, "quick", "reference", ""]).flatmap(
        lambda base: scalars if base == "" else st.just(base)))


def _valid(cfg: ScenarioConfig) -> None:
    assert isinstance(cfg, ScenarioConfig)
    assert math.isfinite(cfg.default_time_step()) and cfg.default_time_step() > 0
    assert load_config_text(cfg.to_toml()) == cfg  # what it accepts, it writes back equal


def load_config_text(text: str) -> ScenarioConfig:
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "run.toml"
        path.write_text(text)
        return load_config(path)


@SETTINGS
@given(document=documents)
def test_any_toml_document_is_a_valid_config_or_a_config_error(document):
    try:
        text = tomli_w.dumps(document)
    except (TypeError, ValueError):
        return  # not representable in TOML (e.g. a list of mixed tables)
    try:
        cfg = load_config_text(text)
    except ConfigError as error:
        assert str(error).startswith(("invalid config (", "cannot read config")), str(error)
        return
    _valid(cfg)


@SETTINGS
@given(updates=st.dictionaries(st.sampled_from(["seed", "geometry.gap_um", "material.surface_energy_mJ_m2",
                                                "powder.region_x_mm", "output.vtk", "numerics.threads",
                                                "material.vdw_max_distance_um", "phases.end_time_s",
                                                "powder.psd.kind", "geometry", "nope.key"]),
                               values, max_size=3))
def test_any_override_is_a_valid_config_or_a_config_error(updates):
    try:
        cfg = preset("quick").with_updates(updates)
    except ConfigError:
        return
    _valid(cfg)


@SETTINGS
@given(raw=st.binary(max_size=64) | st.text(max_size=64).map(str.encode))
def test_any_bytes_are_a_valid_config_or_a_config_error(raw):
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "run.toml"
        path.write_bytes(raw)
        try:
            load_config(path)
        except ConfigError:
            pass
