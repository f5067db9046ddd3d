"""bench/kernel_state_age.py: the pair kernel timed alone at increasing ages of a run's state."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import kernel_state_age  # noqa: E402

from powderbed.config import preset  # noqa: E402
from powderbed.scenarios.spreading import run_spreading  # noqa: E402

TINY = {
    "geometry.length_mm": 0.8, "geometry.width_mm": 0.2, "powder.region_x_mm": [0.2, 0.5],
    "powder.solid_volume_mm3": 0.004, "powder.psd.min_um": 20.0, "phases.deposition_s": 0.01,
    "phases.blade_velocity_mm_s": 50.0, "phases.end_time_s": 0.03, "output.log_interval_s": 0.0025,
    "output.snapshot_interval_s": 0.005, "numerics.threads": 1, "output.vtk": False,
}


def test_points_follow_the_run_from_its_snapshot_and_bad_steps_are_refused(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_spreading(preset("quick").with_updates(TINY), run_dir)
    out = tmp_path / "age.jsonl"
    lines = kernel_state_age.main([str(run_dir), "0.005", "0,30", "-o", str(out)])
    assert [r["steps_after_snapshot"] for r in lines] == [0, 30]
    assert all(r["pair_ns_per_listed_pair"] > 0 and r["listed"] > 0 for r in lines)
    assert lines[1]["rebuilds"] >= lines[0]["rebuilds"] and 0 < lines[0]["touch_flag_share"] <= 1
    assert [json.loads(x) for x in out.read_text().splitlines()] == lines
    with pytest.raises(SystemExit):
        kernel_state_age.main([str(run_dir), "0.005", "30,0"])
    assert "must be non-negative and increasing" in capsys.readouterr().err
