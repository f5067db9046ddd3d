"""Every writer/reader pair returns what the format can hold, equal to round-off (17 digits: exactly)."""

import numpy as np
import pytest

from powderbed.io import FORMATS, detect_format, read_frame, write_frame

# file name, what the format stores: ids, velocities, angular velocities, box, time
CASES = {
    "layer.h5": dict(ids=True, v=True, w=True, box=True, time=True),
    "layer.dump": dict(ids=True, v=True, w=True, box=True, time=True),
    "layer.xyz": dict(ids=True, v=True, w=True, box=True, time=True),
    "layer.data": dict(ids=False, v=True, w=True, box="no periodicity", time=True),
    "layer.csv": dict(ids=True, v=True, w=True, box=False, time=False),
    "layer.txt": dict(ids=True, v=True, w=True, box=False, time=False),
    "layer.yade": dict(ids=False, v=False, w=False, box=False, time=False),
    "layer.vtu": dict(ids=True, v=True, w=True, box=False, time=False),
}


@pytest.mark.parametrize("name", CASES)
def test_round_trip_keeps_what_the_format_holds(layer, tmp_path, name):
    stores = CASES[name]
    path = write_frame(layer, tmp_path / name)
    back = read_frame(path, box=None if stores["box"] is True else layer.box)
    np.testing.assert_array_equal(back.positions, layer.positions)
    np.testing.assert_array_equal(back.radii, layer.radii)
    np.testing.assert_array_equal(back.ids, layer.ids if stores["ids"] else np.arange(len(layer)))
    for key, attribute in (("v", "velocities"), ("w", "angular_velocities")):
        if stores[key]:
            np.testing.assert_array_equal(getattr(back, attribute), getattr(layer, attribute))
        else:
            assert getattr(back, attribute) is None
    if stores["box"] is True:
        np.testing.assert_array_equal(back.box.lo, layer.box.lo)
        np.testing.assert_array_equal(back.box.hi, layer.box.hi)
        np.testing.assert_array_equal(back.box.periodic, layer.box.periodic)
    if stores["box"] == "no periodicity":
        stored = read_frame(path)
        np.testing.assert_array_equal(stored.box.hi, layer.box.hi)
        assert not stored.box.periodic.any()
    assert back.time == layer.time if stores["time"] else np.isnan(back.time)


def test_every_readable_format_has_a_round_trip_case(layer, tmp_path):
    readable = {name for name, module in FORMATS.items() if hasattr(module, "read")}
    covered = {detect_format(write_frame(layer, tmp_path / name)) for name in CASES}
    assert covered == readable


def test_written_files_are_recognised_by_content_or_extension(layer, tmp_path):
    expected = {"layer.h5": "hdf5", "layer.dump": "lammps", "layer.xyz": "xyz", "layer.data": "mercurydpm",
                "layer.csv": "table", "layer.yade": "yade", "layer.vtu": "vtk"}
    for name, fmt in expected.items():
        path = write_frame(layer, tmp_path / name)
        assert detect_format(path) == fmt
        # content detection survives renaming (tables have no signature)
        if fmt != "table":
            renamed = path.rename(tmp_path / f"renamed_{fmt}.bin")
            assert detect_format(renamed) == fmt


def test_lammps_dump_keeps_the_timestep_through_a_round_trip(layer, tmp_path):
    layer.metadata = {"timestep": 123456}
    assert read_frame(write_frame(layer, tmp_path / "a.dump")).metadata["timestep"] == 123456


def test_layer_without_dynamics_round_trips_without_inventing_them(still_layer, tmp_path):
    for name in ("a.h5", "a.dump", "a.xyz", "a.csv"):
        back = read_frame(write_frame(still_layer, tmp_path / name), box=still_layer.box)
        assert back.velocities is None and back.angular_velocities is None
