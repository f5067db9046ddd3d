"""Do this machine's cores scale? Two loops with nothing of the engine in them, on 1 and 2 threads.

    python bench/core_scaling.py [--rounds 3] [-o out.jsonl]

Every 2-thread figure of the engine depends on whether the machine's two (virtual) cores are two
real cores with their own execution units and caches, or share them. This times, each on one
thread (the two halves one after the other) and on two threads (the halves side by side):

- ``compute``: square roots and divisions over 4096 doubles that stay in L1, no memory traffic;
- ``stream``: a sum over 32 MB, memory bandwidth.

Two real cores give 2x on both (measured on AMD EPYC Zen 4, 2026-12-21: 1.97-2.00x and 1.96-2.01x,
with one round of 1.04x when the hypervisor had taken the second vCPU away). Shared execution units
give about 1x on ``compute``; a shared memory channel about 1x on ``stream``. One JSON line per
round and loop: serial_s, parallel_s, speedup.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jsonl import emit  # noqa: E402


@njit(cache=True)
def _compute_half(a, reps, lo, hi):
    acc = 0.0
    for _ in range(reps):
        for i in range(lo, hi):
            x = a[i]
            acc += np.sqrt(x * x + 1.0) * 1.0000001 + x / (x + 2.0)
    return acc


@njit(cache=True)
def _stream_half(a, reps, lo, hi):
    acc = 0.0
    for _ in range(reps):
        for i in range(lo, hi):
            acc += a[i]
    return acc


@njit(cache=True, parallel=True)
def _both(a, reps, compute):
    """The two halves side by side on two threads (``compute``: the L1 loop, else the stream)."""
    out = np.zeros(2)
    half = a.shape[0] // 2
    for c in prange(2):
        if compute:
            out[c] = _compute_half(a, reps, c * half, (c + 1) * half)
        else:
            out[c] = _stream_half(a, reps, c * half, (c + 1) * half)
    return out


LOOPS = {"compute": (_compute_half, True, 4096, 20000), "stream": (_stream_half, False, 4_000_000, 20)}


def time_loop(name: str, scale: float = 1.0) -> dict:
    """One round of loop ``name``: the two halves one after the other, then side by side.
    ``scale`` shrinks the repetitions (a quick check)."""
    half_fn, compute, n, reps = LOOPS[name]
    reps = max(1, int(reps * scale))
    a = np.random.default_rng(0).random(n)
    h = n // 2
    half_fn(a, 1, 0, h)
    numba.set_num_threads(2)
    _both(a, 1, compute)
    start = time.perf_counter()
    serial = half_fn(a, reps, 0, h) + half_fn(a, reps, h, n)
    serial_s = time.perf_counter() - start
    start = time.perf_counter()
    parallel = _both(a, reps, compute).sum()
    parallel_s = time.perf_counter() - start
    if not np.isclose(serial, parallel, rtol=1e-12):
        raise RuntimeError(f"{name}: the two-thread sum {parallel} differs from the serial {serial}")
    return {"loop": name, "serial_s": serial_s, "parallel_s": parallel_s, "speedup": serial_s / parallel_s}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="rounds of each loop (default 3)")
    ap.add_argument("--scale", type=float, default=1.0, help=argparse.SUPPRESS)
    ap.add_argument("-o", "--output", type=Path, help="append the JSON lines to this file")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds {args.rounds} must be at least 1")
    if numba.config.NUMBA_NUM_THREADS < 2:
        raise SystemExit(f"numba has {numba.config.NUMBA_NUM_THREADS} thread(s); this needs 2 "
                         "(unset NUMBA_NUM_THREADS, or run on a machine with 2 cores or more)")
    records = []
    for rnd in range(args.rounds):
        for name in LOOPS:
            records.append(emit({"round": rnd, **time_loop(name, args.scale), "threading_layer": numba.threading_layer(),
                                 "cpu_count": numba.config.NUMBA_NUM_THREADS}, args.output))
    return records


if __name__ == "__main__":
    main()
