"""`powderbed convert` moves a layer between formats and reports what it read."""

from pathlib import Path

import numpy as np
from click.testing import CliRunner

from powderbed.cli import main
from powderbed.io import read_frame

DATA = Path(__file__).parents[1] / "data"


def _run(*args):
    return CliRunner().invoke(main, ["convert", *map(str, args)])


def test_lammps_dump_to_hdf5_keeps_the_last_frame(tmp_path):
    result = _run(DATA / "lammps_granular.dump", tmp_path / "layer.h5")
    assert result.exit_code == 0, result.output
    assert "read 50 particles" in result.output and "frame 4 of 4" in result.output and "periodic: xy" in result.output
    converted = read_frame(tmp_path / "layer.h5")
    original = read_frame(DATA / "lammps_granular.dump")
    np.testing.assert_array_equal(converted.positions, original.positions)
    assert converted.metadata["timestep"] == 600


def test_units_box_and_periodicity_for_a_box_less_table(tmp_path):
    result = _run(DATA / "layer_um.csv", tmp_path / "layer.xyz", "--units", "um", "--box", 0, 0, 0, 500, 500, 200,
                  "--periodic", "xy")
    assert result.exit_code == 0, result.output
    frame = read_frame(tmp_path / "layer.xyz")
    np.testing.assert_allclose(frame.box.hi, [5e-4, 5e-4, 2e-4], rtol=1e-15)
    np.testing.assert_array_equal(frame.box.periodic, [True, True, False])
    np.testing.assert_allclose(frame.radii.max(), 30e-6, rtol=1e-15)


def test_periodicity_override_on_a_file_box(tmp_path):
    result = _run(DATA / "mercurydpm_layer.data", tmp_path / "layer.h5", "--periodic", "y", "--timestep", 0)
    assert result.exit_code == 0, result.output
    frame = read_frame(tmp_path / "layer.h5")
    np.testing.assert_array_equal(frame.box.periodic, [False, True, False])
    assert frame.time == 0.0


def test_headerless_table_with_columns_option(tmp_path):
    source = tmp_path / "spheres.txt"
    source.write_text("1e-4 1e-4 2e-5 2e-5 7\n3e-4 1e-4 2e-5 2e-5 8\n")
    result = _run(source, tmp_path / "layer.vtu", "--columns", "x,y,z,r,-")
    assert result.exit_code == 0, result.output
    assert "bounding box of the spheres" in result.output
    assert (tmp_path / "layer.vtu").stat().st_size > 0


def test_probable_unit_mistake_is_warned_about(tmp_path):
    result = _run(DATA / "layer_um.csv", tmp_path / "layer.h5")
    assert result.exit_code == 0
    assert "if layer_um.csv is not in metres, pass --units" in result.output


def test_malformed_input_is_one_clear_error_without_traceback(tmp_path):
    bad = tmp_path / "bad.dump"
    bad.write_text((DATA / "liggghts_layer.dump").read_text().replace("0.7 0.8", "0.7 oops"))
    result = _run(bad, tmp_path / "out.h5")
    assert result.exit_code == 2  # a bad input, as for every command
    assert f"Error: {bad}, line 12: column ys: 'oops' is not a number" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "out.h5").exists()


def test_unknown_output_extension_names_the_choices(tmp_path):
    result = _run(DATA / "layer.xyz", tmp_path / "out.pdb")
    assert result.exit_code == 2
    assert "cannot tell the output format from the extension" in result.output
