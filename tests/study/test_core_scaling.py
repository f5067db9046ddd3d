"""bench/core_scaling.py and bench/pair_chunks.py: the two-thread probes compute what they time."""

import sys
from pathlib import Path

import numba
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import core_scaling  # noqa: E402
import pair_chunks  # noqa: E402
from engine_kernels import _repeat_pairs, _run_state  # noqa: E402

two_threads = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 numba threads")


@two_threads
def test_core_scaling_times_both_loops_and_checks_their_sums(tmp_path):
    out = tmp_path / "c.jsonl"
    records = core_scaling.main(["--rounds", "1", "--scale", "0.01", "-o", str(out)])
    assert [r["loop"] for r in records] == ["compute", "stream"]
    assert all(r["serial_s"] > 0 and r["parallel_s"] > 0 for r in records)
    assert len(out.read_text().splitlines()) == 2


def test_core_scaling_refuses_no_rounds(capsys):
    with pytest.raises(SystemExit):
        core_scaling.main(["--rounds", "0"])
    assert "--rounds 0 must be at least 1" in capsys.readouterr().err


@two_threads
def test_pair_chunks_splits_the_list_in_two_and_two_threads_give_the_serial_forces(tiny_spreading_run):
    sim = _run_state(tiny_spreading_run, 0.015, 2)
    result = pair_chunks.time_chunks(sim, rounds=1, repeats=2)
    lst, p = sim._list, sim._p
    assert sum(result["chunk_pairs"]) == lst.neighbours.size and min(result["chunk_pairs"]) > 0
    assert all(len(v) == 1 and v[0] > 0 for v in result["ms"].values())
    # the chunks are fixed by the list, not by the threads: the same forces to the bit on 1 and 2 threads
    args = (p.kinematics, lst.row_start, lst.neighbours, lst.owner, lst.spring, lst.flags, lst.radius_jkr,
            lst.bounds, lst.buf, lst.scratch, lst.gathered, sim._prm, sim._cohesive, lst.reach, sim.dt,
            sim._box.periodic, sim._box.lengths, sim.max_overlap_fraction, np.zeros(2))
    saved = [a.copy() for a in (lst.spring, lst.flags, lst.radius_jkr, lst.buf)]
    results = []
    for threads in (2, 1):
        for a, s in zip((lst.spring, lst.flags, lst.radius_jkr, lst.buf), saved):
            a[...] = s
        numba.set_num_threads(threads)
        _repeat_pairs(1, args)
        results.append([a.copy() for a in (lst.buf, lst.spring, lst.radius_jkr)])
    assert np.abs(results[0][0]).max() > 0  # forces were computed
    for two, one in zip(*results):
        np.testing.assert_array_equal(two, one)


def test_pair_chunks_refuses_a_list_in_one_chunk(tiny_spreading_run):
    sim = _run_state(tiny_spreading_run, 0.015, 1)
    with pytest.raises(ValueError, match="split into 1 chunk"):
        pair_chunks.time_chunks(sim, rounds=1, repeats=1)


def test_pair_chunks_main_refuses_bad_counts(tiny_spreading_run, capsys):
    with pytest.raises(SystemExit):
        pair_chunks.main([str(tiny_spreading_run), "--at", "0.015", "--repeats", "0"])
    assert "--repeats 0 must be at least 1" in capsys.readouterr().err
