"""The pair kernel on two threads against its two chunks one after the other, on a run's state.

    python bench/pair_chunks.py LAYER_DIR --at 0.1 [--rounds 8] [--repeats 30] [-o out.jsonl]

``engine_kernels.py`` times the pair kernel on T threads; this asks why two threads give what
they give. The run's state at ``--at`` (as ``engine_kernels --from-run`` sets it up, with the list
split into 2 chunks) is timed four ways, taking turns, the state restored before each:

- ``parallel``: both chunks on two threads (what a 2-thread run does);
- ``serial``: both chunks on one thread, one after the other;
- ``chunk0`` / ``chunk1``: each chunk alone on one thread.

If parallel is about max(chunk0, chunk1) the two threads work side by side as they should;
parallel above that (up to serial or beyond) means they slow each other down (shared caches or
memory, or a vCPU the hypervisor took away). One JSON line: the pairs of each chunk, and per case
the median and minimum ms per call and every round's figure.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from engine_kernels import _repeat_pairs, _run_state  # noqa: E402
from jsonl import emit  # noqa: E402

CASES = ("parallel", "serial", "chunk0", "chunk1")


def time_chunks(sim, rounds: int, repeats: int) -> dict:
    """ms per ``pair_forces`` call of each case (lists over rounds) on ``sim``'s state, 2 chunks."""
    sim.step(0)
    sim._ensure_list()
    lst, p = sim._list, sim._p
    b = lst.bounds
    if b.size != 3:
        raise ValueError(f"the list is split into {b.size - 1} chunk(s); this needs a simulation on 2 threads")

    def args(bounds, worst):
        return (p.kinematics, lst.row_start, lst.neighbours, lst.owner, lst.spring, lst.flags, lst.radius_jkr,
                bounds, lst.buf, lst.scratch, lst.gathered, sim._prm, sim._cohesive, lst.reach, sim.dt,
                sim._box.periodic, sim._box.lengths, sim.max_overlap_fraction, worst)

    both = args(b, np.zeros(2))
    # a chunk alone: the other chunk given no rows, so each keeps its own buffer and scratch
    cases = {"parallel": (2, both), "serial": (1, both),
             "chunk0": (1, args(np.array([b[0], b[1], b[1]]), np.zeros(2))),
             "chunk1": (1, args(np.array([b[1], b[1], b[2]]), np.zeros(2)))}
    state = [p.kinematics, p.velocities, p.omegas, lst.spring, lst.flags, lst.radius_jkr, lst.buf]
    saved = [a.copy() for a in state]

    def restore():
        for a, s in zip(state, saved):
            a[...] = s

    for threads, a in cases.values():
        numba.set_num_threads(threads)
        restore()
        _repeat_pairs(1, a)
    out = {k: [] for k in CASES}
    for _ in range(rounds):
        for key, (threads, a) in cases.items():
            numba.set_num_threads(threads)
            restore()
            start = time.perf_counter()
            _repeat_pairs(repeats, a)
            out[key].append((time.perf_counter() - start) / repeats * 1e3)
    restore()
    pairs = [int(lst.row_start[b[c + 1]] - lst.row_start[b[c]]) for c in range(2)]
    return {"n": len(p), "chunk_pairs": pairs, "ms": out}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path, help="a layer of a run with snapshots")
    ap.add_argument("--at", type=float, required=True, help="simulated time of the state (s)")
    ap.add_argument("--rounds", type=int, default=8, help="turns of the four cases (default 8)")
    ap.add_argument("--repeats", type=int, default=30, help="calls per case and round (default 30)")
    ap.add_argument("-o", "--output", type=Path, help="append the JSON line to this file")
    args = ap.parse_args(argv)
    for name in ("rounds", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} {getattr(args, name)} must be at least 1")
    if numba.config.NUMBA_NUM_THREADS < 2:
        raise SystemExit(f"numba has {numba.config.NUMBA_NUM_THREADS} thread(s); this needs 2")
    sim = _run_state(args.layer_dir, args.at, 2)
    result = time_chunks(sim, args.rounds, args.repeats)
    record = {"layer": str(args.layer_dir), "at_s": args.at, "n": result["n"], "chunk_pairs": result["chunk_pairs"],
              "rounds": args.rounds, "repeats": args.repeats, "threading_layer": numba.threading_layer()}
    for key, values in result["ms"].items():
        record[f"{key}_ms_median"] = statistics.median(values)
        record[f"{key}_ms_min"] = min(values)
        record[f"{key}_ms"] = values
    return emit(record, args.output)


if __name__ == "__main__":
    main()
