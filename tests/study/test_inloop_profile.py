"""bench/inloop_profile.py: the timed copy of the step loop is the engine's loop, step for step."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import inloop_profile  # noqa: E402
from engine_kernels import _run_state  # noqa: E402


@pytest.fixture(scope="module")
def run_dir(tiny_spreading_run):
    return tiny_spreading_run


def test_the_timed_loop_moves_the_particles_exactly_as_the_engine(run_dir):
    # from the same state, across list rebuilds (the falling powder rebuilds every few dozen steps)
    probe, engine = _run_state(run_dir, 0.005, 1), _run_state(run_dir, 0.005, 1)
    record = inloop_profile.profile_in_loop(probe, 400)
    engine.step(400)
    assert record["rebuilds"] >= 1
    assert probe.rebuild_count == engine.rebuild_count
    np.testing.assert_array_equal(probe.positions, engine.positions)
    np.testing.assert_array_equal(probe.velocities, engine.velocities)
    np.testing.assert_array_equal(probe.angular_velocities, engine.angular_velocities)
    parts = record["pair_ms"] + record["finish_ms"] + record["loop_ms"]
    assert 0 < parts <= record["step_ms"] and record["rebuild_s"] > 0


def test_the_command_prints_and_appends_one_line(run_dir, tmp_path, capsys):
    out = tmp_path / "p.jsonl"
    record = inloop_profile.main([str(run_dir), "--at", "0.005", "--steps", "60", "--repeats", "2", "-o", str(out)])
    assert json.loads(out.read_text()) == record == json.loads(capsys.readouterr().out)
    assert record["in_loop"]["pair_ms"] > 0 and record["alone_pair_ms"] > 0 and record["engine_step_ms"] > 0
    p10, p50, p90 = record["in_loop"]["pair_ns_per_listed_pair_p10_p50_p90"]
    assert 0 < p10 <= p50 <= p90
    with pytest.raises(SystemExit):
        inloop_profile.main([str(run_dir), "--at", "0.005", "--steps", "0"])


def test_the_throughput_bench_splits_a_window_with_the_in_loop_times(run_dir, tmp_path):
    import spreading_throughput

    lines = spreading_throughput.main([str(run_dir), "--at", "0.005", "--steps", "60", "--rounds", "2", "--no-peer",
                                       "-o", str(tmp_path / "t.jsonl")])
    native = [r for r in lines if r.get("engine") == "native"]
    assert len(native) == 1 and native[0]["particle_steps_per_s"] > 0
    shares = native[0]["time_share"]
    assert set(shares) == {"rebuild", "pair_kernel", "particle_kernel", "walls", "python_and_other"}
    assert sum(shares.values()) == pytest.approx(1.0, abs=1e-3)
    assert min(v for k, v in shares.items() if k != "python_and_other") >= 0
    assert 0.2 < shares["pair_kernel"] + shares["particle_kernel"] + shares["walls"] + shares["rebuild"] <= 1.0
    assert native[0]["pair_kernel_alone_over_in_loop"] > 0
    assert native[0]["system_cpu_s_per_wall_s"] >= 0 and native[0]["minor_page_faults_per_1000_steps"] >= 0


def test_the_frozen_state_probe_times_every_case_from_the_same_state(run_dir, tmp_path):
    import frozen_state

    sim = _run_state(run_dir, 0.005, 1)
    before = sim.positions.copy()
    ms = frozen_state.measure(sim, 1, 2)
    assert set(ms) == set(frozen_state.CASES) and all(len(v) == 2 and min(v) > 0 for v in ms.values())
    np.testing.assert_array_equal(sim.positions, before)  # the state is put back
    out = tmp_path / "f.jsonl"
    record = frozen_state.main([str(run_dir), "--at", "0.005", "--rounds", "1", "--gamma-mJ", "0", "-o", str(out)])
    assert record["cohesive"] is False and json.loads(out.read_text()) == record


def test_the_throughput_bench_pairs_each_native_round_with_the_peer_round_after_it():
    import spreading_throughput

    ratios, median = spreading_throughput.paired_ratios([10.0, 12.0, 8.0], [5.0, 4.0, 5.0])
    assert ratios == [2.0, 3.0, 1.6] and median == 2.0
    with pytest.raises(ValueError, match="as many peer rounds"):
        spreading_throughput.paired_ratios([1.0, 2.0], [1.0])
