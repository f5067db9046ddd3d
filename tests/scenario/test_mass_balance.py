"""The mass balance puts every particle in exactly one place: layer, under the blade, heap, or removed by its bound."""

import numpy as np
import pytest

from powderbed.scenarios.mass_balance import CATEGORIES, LOG_COLUMNS, mass_balance

R = 10e-6
L = 2e-3
LO = np.array([0.0, -np.inf, -2 * R])
HI = np.array([L, np.inf, np.inf])
#: blade front face at x = 1 mm, 0.5 mm thick: back face at 0.5 mm
FRONT, THICK = 1e-3, 0.5e-3


def _sphere_volume(r):
    return 4.0 / 3.0 * np.pi * np.asarray(r) ** 3


def test_each_particle_lands_in_the_category_its_position_names():
    positions = np.array([
        [0.2e-3, 0.0, 20e-6],    # behind the back face: layer
        [0.499e-3, 0.0, 20e-6],  # just behind the back face: layer
        [0.5e-3, 0.0, 20e-6],    # on the back face: under the blade
        [0.8e-3, 0.0, 20e-6],    # under the blade
        [1.0e-3, 0.0, 20e-6],    # on the front face: under the blade
        [1.2e-3, 0.0, 20e-6],    # heap
        [1.9e-3, 0.0, 150e-6],   # heap (high up)
        [-1e-6, 0.0, 20e-6],     # behind x = 0, not yet removed by the engine
        [2.1e-3, 0.0, 20e-6],    # past x = L
        [1.2e-3, 0.0, -30e-6],   # below the substrate
        [-1e-6, 0.0, -30e-6],    # behind x = 0 and below: x is the first bound crossed
    ])
    radii = np.array([R, 2 * R, R, R, R, 3 * R, R, R, R, R, 2 * R])
    balance = mass_balance(positions, radii, FRONT, THICK, LO, HI)
    expected = {"layer": [0, 1], "under_blade": [2, 3, 4], "heap": [5, 6], "removed_x_min": [7, 10],
                "removed_x_max": [8], "removed_z_min": [9], "removed_other": []}
    for category, members in expected.items():
        assert balance.counts[category] == len(members), category
        assert balance.volumes_m3[category] == pytest.approx(float(np.sum(_sphere_volume(radii[members]))),
                                                             rel=1e-12, abs=0.0), category
    assert balance.total_count == len(radii)
    assert balance.total_volume_m3 == pytest.approx(float(_sphere_volume(radii).sum()), rel=1e-12)


def test_removed_tallies_of_the_engine_are_added_by_bound():
    tally = {"x_min": [3, 3e-15], "x_max": [5, 5e-15], "y_min": [0, 0.0], "y_max": [1, 1e-15],
             "z_min": [2, 2e-15], "z_max": [1, 1e-15]}
    balance = mass_balance(np.array([[0.2e-3, 0.0, 20e-6]]), [R], FRONT, THICK, LO, HI, tally)
    assert balance.counts == {"layer": 1, "under_blade": 0, "heap": 0, "removed_x_min": 3, "removed_x_max": 5,
                              "removed_z_min": 2, "removed_other": 2}
    assert balance.volumes_m3["removed_other"] == pytest.approx(2e-15)
    assert balance.total_count == 13


def test_random_powder_is_counted_exactly_once_whatever_the_blade_position():
    rng = np.random.default_rng(4)
    n = 2000
    positions = np.column_stack([rng.uniform(-0.2e-3, 2.2e-3, n), rng.uniform(0, 0.2e-3, n),
                                 rng.uniform(-60e-6, 300e-6, n)])
    radii = rng.uniform(6e-6, 40e-6, n)
    total = float(_sphere_volume(radii).sum())
    for front in (-1e-3, 0.0, 0.3e-3, 1.0e-3, 2.0e-3, 3.0e-3):
        b = mass_balance(positions, radii, front, THICK, LO, HI)
        assert b.total_count == n
        assert b.total_volume_m3 == pytest.approx(total, rel=1e-12)
    # blade past the end: nothing in the domain is in front of it
    assert mass_balance(positions, radii, 3.0e-3, THICK, LO, HI).counts["heap"] == 0


def test_log_fields_and_summary_dict_carry_every_category():
    b = mass_balance(np.array([[1.5e-3, 0.0, 20e-6]]), [R], FRONT, THICK, LO, HI)
    fields = b.log_fields()
    assert tuple(fields) == LOG_COLUMNS
    assert fields["heap_count"] == 1 and float(fields["heap_volume_mm3"]) == pytest.approx(_sphere_volume(R) * 1e9)
    d = b.to_dict()
    assert set(d) == set(CATEGORIES) | {"total"}
    assert d["total"]["count"] == 1


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="differ in length"):
        mass_balance(np.zeros((2, 3)), [R], FRONT, THICK, LO, HI)
    with pytest.raises(ValueError, match="thickness"):
        mass_balance(np.zeros((1, 3)), [R], FRONT, 0.0, LO, HI)
