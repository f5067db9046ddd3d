"""bench/kernel_ab.py: one kernel of two checkouts timed in turns in one process."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))
import kernel_ab  # noqa: E402


def test_the_list_builder_against_itself_gives_the_same_bits_and_one_line_per_thread_count(tiny_spreading_run,
                                                                                            tmp_path):
    out = tmp_path / "ab.jsonl"
    lines = kernel_ab.main([str(tiny_spreading_run), "--other", str(ROOT), "--kernel", "build", "--at", "0.02",
                            "--threads", "1", "2", "--rounds", "2", "--calls", "2", "-o", str(out)])
    assert [line["threads"] for line in lines] == [1, 2]
    for line in lines:
        assert line["same_bits"] and line["unit"] == "ms_per_build"
        assert line["this_median"] > 0 and line["other_median"] > 0 and line["other_over_this"] > 0
        assert line["listed_pairs"] > 0 and line["n"] > 0
    assert len(out.read_text().splitlines()) == 2


def test_a_changed_kernel_is_refused(tiny_spreading_run, tmp_path):
    """A version whose list differs (here each row in descending order) is not timed: the tool times
    bit-identical changes only."""
    engine = tmp_path / "other" / "src" / "powderbed" / "engine"
    engine.mkdir(parents=True)
    source = (ROOT / "src" / "powderbed" / "engine" / "neighbours.py").read_text()
    changed = source.replace("while w > lo and neighbours[w - 1] > v:", "while w > lo and neighbours[w - 1] < v:")
    assert changed != source
    (engine / "neighbours.py").write_text(changed)
    with pytest.raises(SystemExit, match="different results"):
        kernel_ab.main([str(tiny_spreading_run), "--other", str(tmp_path / "other"), "--kernel", "build",
                        "--at", "0.02", "--rounds", "1", "--calls", "1"])


def test_a_checkout_without_the_engine_file_is_named(tmp_path, tiny_spreading_run):
    with pytest.raises(SystemExit, match="no src/powderbed/engine/forces.py"):
        kernel_ab.main([str(tiny_spreading_run), "--other", str(tmp_path), "--kernel", "pair"])
