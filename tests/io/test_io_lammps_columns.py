"""LAMMPS dump column variants: unwrapped and scaled coordinates, diameters, unit styles, frames."""

import numpy as np
import pytest

from powderbed.io import FormatError, iter_frames, read_frame


def _dump(atoms_header, rows, bounds="pp pp ff", box=((0, 1e-3), (0, 1e-3), (0, 1e-3)), prefix="", timestep=0):
    lines = [prefix.rstrip("\n")] if prefix else []
    lines += ["ITEM: TIMESTEP", str(timestep), "ITEM: NUMBER OF ATOMS", str(len(rows)), f"ITEM: BOX BOUNDS {bounds}"]
    lines += [f"{lo} {hi}" for lo, hi in box]
    lines += [f"ITEM: ATOMS {atoms_header}", *rows]
    return "\n".join(lines) + "\n"


def _read(tmp_path, text, **options):
    path = tmp_path / "a.dump"
    path.write_text(text)
    return read_frame(path, **options)


def test_unwrapped_coordinates_are_wrapped_into_periodic_axes_only(tmp_path):
    frame = _read(tmp_path, _dump("id xu yu zu radius", ["1 1.25e-3 -0.25e-3 1.5e-3 1e-5"],
                                  box=((0, 1e-3), (0, 1e-3), (0, 2e-3))))
    np.testing.assert_allclose(frame.positions[0], [0.25e-3, 0.75e-3, 1.5e-3], rtol=1e-12)
    # along the open z axis a centre beyond the box is an error, not wrapped into it
    with pytest.raises(FormatError, match="outside the box along z"):
        _read(tmp_path, _dump("id xu yu zu radius", ["1 1.25e-3 -0.25e-3 1.5e-3 1e-5"]))


def test_shrink_wrapped_faces_enclose_atoms_that_moved_past_them_and_fixed_faces_do_not(tmp_path):
    # LAMMPS moves a shrink-wrapped face (s, m) only at a neighbour-list rebuild, so a dump between two
    # rebuilds can show an atom past it (seen: 1.1 um behind x lo of a `boundary m p fm` spreading run)
    rows = ["1 -0.0154087 2e-4 3e-4 1e-5", "2 1e-3 2e-4 5e-4 1e-5"]
    frame = _read(tmp_path, _dump("id x y z radius", rows, bounds="mm pp fm",
                                  box=((-0.0154076, 2.2e-3), (0, 1e-3), (0, 4e-4))))
    np.testing.assert_array_equal(frame.box.lo, [-0.0154087, 0, 0])
    np.testing.assert_array_equal(frame.box.hi, [2.2e-3, 1e-3, 5e-4])  # z hi is m: moved out to 5e-4
    np.testing.assert_array_equal(frame.positions[:, 0], [-0.0154087, 1e-3])
    # a fixed face (f) is a wall the atom may not pass: still an error
    with pytest.raises(FormatError, match="outside the box along z"):
        _read(tmp_path, _dump("id x y z radius", ["1 1e-4 2e-4 -1e-5 1e-5"], bounds="mm pp fm"))


def test_scaled_coordinates_use_the_box_origin_and_lengths(tmp_path):
    text = _dump("id xs ys zs diameter", ["1 0.5 0.25 0.1 4e-5"], box=((-1e-3, 1e-3), (0, 2e-3), (1e-3, 2e-3)))
    frame = _read(tmp_path, text)
    np.testing.assert_allclose(frame.positions[0], [0.0, 0.5e-3, 1.1e-3], rtol=1e-12, atol=1e-18)
    assert frame.radii[0] == 2e-5


def test_wrapped_columns_win_over_unwrapped_ones(tmp_path):
    frame = _read(tmp_path, _dump("id x y z xu yu zu radius", ["1 1e-4 2e-4 3e-4 9 9 9 1e-5"]))
    np.testing.assert_array_equal(frame.positions[0], [1e-4, 2e-4, 3e-4])


def test_cgs_unit_style_converts_lengths_velocities_and_time(tmp_path):
    text = _dump("id x y z radius vx vy vz omegax omegay omegaz", ["1 0.01 0.02 0.03 0.001 2 0 0 5 0 0"],
                 box=((0, 0.1), (0, 0.1), (0, 0.1)), prefix="ITEM: UNITS\ncgs\nITEM: TIME\n0.5\n")
    frame = _read(tmp_path, text)
    np.testing.assert_allclose(frame.positions[0], [1e-4, 2e-4, 3e-4], rtol=1e-15)
    assert frame.radii[0] == pytest.approx(1e-5, rel=1e-15)
    assert frame.velocities[0, 0] == pytest.approx(0.02, rel=1e-15)
    assert frame.angular_velocities[0, 0] == 5.0
    assert frame.time == 0.5
    np.testing.assert_allclose(frame.box.hi, [1e-3] * 3, rtol=1e-15)


def test_micro_unit_style_scales_time_and_angular_velocity(tmp_path):
    text = _dump("id x y z radius vx vy vz omegax omegay omegaz", ["1 100 200 300 20 1 0 0 1 0 0"],
                 box=((0, 1000), (0, 1000), (0, 1000)), prefix="ITEM: UNITS\nmicro\nITEM: TIME\n3\n")
    frame = _read(tmp_path, text)
    np.testing.assert_allclose(frame.positions[0], [1e-4, 2e-4, 3e-4], rtol=1e-15)
    assert frame.velocities[0, 0] == pytest.approx(1.0, rel=1e-15)  # um/us = m/s
    assert frame.angular_velocities[0, 0] == pytest.approx(1e6, rel=1e-15)  # 1/us
    assert frame.time == pytest.approx(3e-6, rel=1e-15)


def test_atomic_unit_styles_need_an_explicit_length_unit(tmp_path):
    text = _dump("id x y z radius", ["1 1 2 3 0.5"], box=((0, 10), (0, 10), (0, 10)), prefix="ITEM: UNITS\nmetal\n")
    with pytest.raises(FormatError, match="dump declares LAMMPS units 'metal'.*pass units="):
        _read(tmp_path, text)
    assert _read(tmp_path, text, units="nm").radii[0] == pytest.approx(0.5e-9, rel=1e-15)


def test_user_units_scale_a_dump_without_a_units_item(tmp_path):
    frame = _read(tmp_path, _dump("id x y z radius", ["1 100 200 300 20"], box=((0, 1000),) * 3), units="um")
    np.testing.assert_allclose(frame.positions[0], [1e-4, 2e-4, 3e-4], rtol=1e-15)


def test_multi_frame_dump_iterates_in_order_and_picks_by_timestep(tmp_path):
    text = "".join(_dump("id x y z radius", [f"1 {k}e-4 1e-4 1e-4 1e-5"], timestep=100 * k) for k in range(1, 4))
    path = tmp_path / "run.dump"
    path.write_text(text)
    assert [f.positions[0, 0] for f in iter_frames(path)] == [1e-4, 2e-4, 3e-4]
    assert read_frame(path).metadata["timestep"] == 300
    assert read_frame(path, timestep=200).positions[0, 0] == 2e-4
    assert read_frame(path).metadata["source"]["frames_in_file"] == 3


def test_a_used_column_given_twice_is_ambiguous(tmp_path):
    with pytest.raises(FormatError, match="column 'x' appears more than once"):
        _read(tmp_path, _dump("id x x y z radius", ["1 1e-4 2e-4 1e-4 1e-4 1e-5"]))


def test_an_ignored_column_may_repeat_as_liggghts_writes_type_twice(tmp_path):
    assert len(_read(tmp_path, _dump("id type type x y z radius", ["1 1 1 1e-4 1e-4 1e-4 1e-5"]))) == 1


def test_text_columns_such_as_element_names_are_ignored(tmp_path):
    frame = _read(tmp_path, _dump("id element x y z radius", ["1 Al 1e-4 1e-4 1e-4 1e-5"]))
    assert frame.radii.tolist() == [1e-5]
