"""bench/kernel_state_age.py: the pair kernel timed alone at increasing ages of a run's state."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import kernel_state_age  # noqa: E402


def test_points_follow_the_run_from_its_snapshot_and_bad_steps_are_refused(tiny_spreading_run, tmp_path, capsys):
    run_dir = tiny_spreading_run
    out = tmp_path / "age.jsonl"
    lines = kernel_state_age.main([str(run_dir), "0.005", "0,30", "-o", str(out)])
    assert [r["steps_after_snapshot"] for r in lines] == [0, 30]
    assert all(r["pair_ns_per_listed_pair"] > 0 and r["listed"] > 0 for r in lines)
    assert lines[1]["rebuilds"] >= lines[0]["rebuilds"] and 0 < lines[0]["touch_flag_share"] <= 1
    assert [json.loads(x) for x in out.read_text().splitlines()] == lines
    with pytest.raises(SystemExit):
        kernel_state_age.main([str(run_dir), "0.005", "30,0"])
    assert "must be non-negative and increasing" in capsys.readouterr().err
