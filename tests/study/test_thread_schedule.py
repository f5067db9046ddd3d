"""bench/thread_schedule.py: threading set-ups taking turns, each turn a process of its own."""

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import thread_schedule  # noqa: E402


def test_a_variant_is_a_threading_layer_and_a_chunk_count():
    assert thread_schedule.parse_variant("tbb:4") == ("tbb", 4)
    assert thread_schedule.parse_variant("omp-active:1") == ("omp-active", 1)
    for bad in ("gomp:1", "tbb", "tbb:0", "omp:x"):
        with pytest.raises(argparse.ArgumentTypeError, match="LAYER:CHUNKS"):
            thread_schedule.parse_variant(bad)


def test_each_variant_gets_its_layer_and_wait_policy_and_nothing_left_from_the_caller(monkeypatch):
    monkeypatch.setenv("OMP_WAIT_POLICY", "passive")
    assert thread_schedule.variant_environment("omp")["NUMBA_THREADING_LAYER"] == "omp"
    assert "OMP_WAIT_POLICY" not in thread_schedule.variant_environment("omp")
    assert thread_schedule.variant_environment("omp-active")["OMP_WAIT_POLICY"] == "active"
    assert thread_schedule.variant_environment("tbb")["NUMBA_THREADING_LAYER"] == "tbb"


def test_turns_alternate_the_variants_and_report_each_turn(tiny_spreading_run, tmp_path):
    out = tmp_path / "s.jsonl"
    lines = thread_schedule.main([str(tiny_spreading_run), "--at", "0.005", "--steps", "40", "--threads", "1",
                                  "--turns", "2", "--variants", "omp:1", "omp:3", "-o", str(out)])
    rows = [r for r in lines if not r.get("summary")]
    assert [r["variant"] for r in rows] == ["omp:1", "omp:3"]
    assert all(len(r["turns_particle_steps_per_s"]) == 2 and r["min"] <= r["particle_steps_per_s"] <= r["max"]
               for r in rows)
    assert lines[-1]["over_baseline"]["0.005"]["omp:1"] == 1.0
    assert len(out.read_text().splitlines()) == 3
