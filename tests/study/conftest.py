"""Shared fixtures of the study and benchmark-script tests."""

import pytest

from powderbed.config import preset
from powderbed.scenarios.spreading import run_spreading

#: a spreading run small enough for the benchmark scripts' tests: 0.8 mm x 0.2 mm, 0.03 s, a
#: snapshot every 5 ms (the falling powder rebuilds its list every few dozen steps)
TINY_SPREADING = {
    "geometry.length_mm": 0.8, "geometry.width_mm": 0.2, "powder.region_x_mm": [0.2, 0.5],
    "powder.solid_volume_mm3": 0.004, "powder.psd.min_um": 20.0, "phases.deposition_s": 0.01,
    "phases.blade_velocity_mm_s": 50.0, "phases.end_time_s": 0.03, "output.log_interval_s": 0.0025,
    "output.snapshot_interval_s": 0.005, "numerics.threads": 1, "output.vtk": False,
}


@pytest.fixture(scope="module")
def tiny_spreading_run(tmp_path_factory):
    """Directory of a finished tiny spreading run with snapshots (``TINY_SPREADING``)."""
    out = tmp_path_factory.mktemp("tiny_spreading") / "run"
    run_spreading(preset("quick").with_updates(TINY_SPREADING), out)
    return out
