"""Scenario config: defaults are SPEC.md 3, presets round-trip, every bad input gives one named error."""

import math
import tomllib

import pytest

from powderbed.config import ConfigError, ScenarioConfig, load_config, preset


def test_defaults_are_the_reference_setup_of_spec_section_3():
    cfg = preset("reference")
    assert cfg == ScenarioConfig()
    g, ph, p = cfg.geometry, cfg.phases, cfg.powder
    assert (g.length_mm, g.width_mm, g.gap_um, g.blade_thickness_mm, g.blade_start_x_mm) == (10.0, 1.0, 100.0, 0.5, 0.0)
    assert (ph.deposition_s, ph.blade_velocity_mm_s, ph.end_time_s) == (0.2, 10.0, 1.5)
    assert cfg.spreading_end_s() == pytest.approx(1.2)
    assert p.region_x_mm == (0.5, 2.5) and p.solid_volume_mm3 == 0.75
    assert (p.psd.d10_um, p.psd.d50_um, p.psd.d90_um, p.psd.min_um, p.psd.max_um) == (24, 37, 56, 12, 79)
    m = cfg.material.to_material()
    assert (m.density, m.youngs_modulus, m.poisson_ratio) == (4430, 2.3e6, 0.4)
    assert (m.friction, m.normal_dissipation) == (0.1, 5e-6)
    assert (m.vdw_min_distance, m.vdw_max_distance) == pytest.approx((1.65e-10, 1e-6))
    # default dt = 0.2 Rayleigh time of the smallest (6 um radius) particle
    assert cfg.default_time_step() == pytest.approx(0.2 * m.rayleigh_time(6e-6))


def test_quick_preset_keeps_physics_and_phase_sequence():
    quick, ref = preset("quick"), preset("reference")
    assert quick.material == ref.material and quick.powder.psd == ref.powder.psd
    assert quick.geometry.gap_um == ref.geometry.gap_um
    assert quick.phases.blade_velocity_mm_s == ref.phases.blade_velocity_mm_s
    assert quick.phases.deposition_s > 0 and quick.phases.end_time_s > quick.spreading_end_s()
    # the initial heap has the same solid height (volume per area) as the reference
    def solid_height(c):
        return c.powder.solid_volume_mm3 / ((c.powder.region_x_mm[1] - c.powder.region_x_mm[0]) * c.geometry.width_mm)
    assert solid_height(quick) == pytest.approx(solid_height(ref))


def test_medium_preset_is_the_reference_at_a_quarter_of_the_width_with_the_same_powder_per_area():
    medium, ref = preset("medium"), preset("reference")
    assert medium.geometry.width_mm == 0.25
    assert medium.powder.solid_volume_mm3 / medium.geometry.width_mm == ref.powder.solid_volume_mm3 / ref.geometry.width_mm
    # nothing else differs: physics, length, heap position, phases, time step, output
    same = medium.with_updates({"geometry.width_mm": 1.0, "powder.solid_volume_mm3": 0.75})
    assert same == ref


def test_half_width_preset_is_the_reference_at_half_the_width_with_the_same_powder_per_area():
    half, ref = preset("half_width"), preset("reference")
    assert half.geometry.width_mm == 0.5
    assert half.powder.solid_volume_mm3 / half.geometry.width_mm == ref.powder.solid_volume_mm3 / ref.geometry.width_mm
    assert half.with_updates({"geometry.width_mm": 1.0, "powder.solid_volume_mm3": 0.75}) == ref


@pytest.mark.parametrize("name", ["quick", "medium", "half_width", "reference"])
def test_commented_toml_reads_back_identically(name, tmp_path):
    cfg = preset(name)
    text = cfg.to_toml()
    body = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    assert all("  # " in line for line in body if not line.startswith("[")), "every key carries a comment"
    path = tmp_path / "run.toml"
    path.write_text(text)
    assert load_config(path) == cfg
    assert load_config(name) == cfg


def test_with_updates_is_a_validated_copy():
    cfg = preset("reference")
    new = cfg.with_updates({"material.surface_energy_mJ_m2": 0.25, "seed": 2})
    assert new.material.surface_energy_mJ_m2 == 0.25 and new.seed == 2
    assert cfg.material.surface_energy_mJ_m2 == 0.1 and cfg.seed == 1
    median_form = cfg.with_updates({"powder.psd.d10_um": None, "powder.psd.d50_um": None, "powder.psd.d90_um": None,
                                    "powder.psd.median_um": 37.0, "powder.psd.sigma_ln": 0.3306})
    assert median_form.powder.psd.distribution().sigma_ln == 0.3306
    with pytest.raises(ConfigError, match="material.surface_energy_mJ_m2"):
        cfg.with_updates({"material.surface_energy_mJ_m2": -1.0})


def test_volume_table_psd_from_toml(tmp_path):
    path = tmp_path / "table.toml"
    path.write_text('base = "reference"\n[powder.psd]\nkind = "table"\ntable_diameter_um = [15.0, 30.0, 60.0]\n'
                    'table_cumulative_fraction = [0.0, 0.4, 1.0]\ntable_weighting = "volume"\n')
    cfg = load_config(path)
    assert cfg.powder.psd.largest_diameter() == pytest.approx(60e-6)
    assert cfg.default_time_step() == pytest.approx(0.2 * cfg.material.to_material().rayleigh_time(7.5e-6))


def _error_for(updates):
    with pytest.raises(ConfigError) as info:
        preset("reference").with_updates(updates)
    return str(info.value)


@pytest.mark.parametrize("updates, key, allowed", [
    ({"geometry.gap_um": "wide"}, "geometry.gap_um", "valid number"),                  # wrong type
    ({"geometry.width_mm": -1.0}, "geometry.width_mm", "greater than 0"),              # negative
    ({"material.poisson_ratio": 0.7}, "material.poisson_ratio", "less than 0.5"),     # out of range
    ({"numerics.max_overlap_fraction": 1.5}, "numerics.max_overlap_fraction", "less than 1"),
    ({"seed": 1.5}, "seed", "valid integer"),
    ({"geometry.gap_um": 60.0}, "geometry.gap_um", "> 79"),                            # gap below largest particle
    ({"powder.region_x_mm": [0.5, 11.0]}, "powder.region_x_mm", "within"),             # region outside the domain
    ({"powder.region_x_mm": [2.0, 1.0]}, "powder.region_x_mm", "smaller than end"),
    ({"powder.region_height_mm": 0.2}, "powder.region_height_mm", "allowed >="),       # region cannot hold the powder
    ({"phases.end_time_s": 1.0}, "phases.end_time_s", "allowed >= 1.2"),              # ends before the blade arrives
    ({"numerics.dt_s": 1e-5}, "numerics.dt_s", "allowed <="),                          # time step far too large
    ({"powder.psd.d50_um": 60.0}, "powder.psd", "d10_um < d50_um < d90_um"),
    ({"powder.psd.median_um": 40.0}, "powder.psd", "not a mix"),
])
def test_each_bad_value_names_its_key_and_the_allowed_range(updates, key, allowed):
    message = _error_for(updates)
    assert key in message and allowed in message
    assert "\n" not in message  # one problem, one line


def test_unknown_key_is_named_with_a_suggestion(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("[geometry]\ngap_mu = 100.0\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message and "geometry.gap_mu" in message and "did you mean 'gap_um'" in message


def test_unknown_section_and_broken_toml_and_missing_file(tmp_path):
    assert "unknown key 'blade'" in _error_for({"blade.speed": 1.0})
    broken = tmp_path / "broken.toml"
    broken.write_text("[geometry\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(broken)
    with pytest.raises(ConfigError, match="neither an existing file nor a preset"):
        load_config(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="available presets"):
        preset("huge")


def test_automatic_region_height_holds_the_powder_at_the_insertion_packing_fraction():
    cfg = preset("reference")
    h = cfg.region_height_m()
    solid_fraction = 0.75e-9 / (2e-3 * 1e-3 * (h - 79e-6))
    assert solid_fraction == pytest.approx(cfg.powder.insertion_packing_fraction)
    assert cfg.domain_height_m() > h and math.isfinite(h)


def test_to_dict_is_the_toml_content():
    cfg = preset("quick")
    assert tomllib.loads(cfg.to_toml()) == cfg.to_dict()
