"""Where a spreading window's time goes, timed inside the step loop itself (issue 12).

    python bench/inloop_profile.py LAYER_DIR --at 0.4 [--steps 2000] [--threads 2] [-o out.jsonl]

``bench/spreading_throughput.py`` splits a window's wall time by timing the kernels alone on the
window's final state; what they do not account for ("rest", up to a quarter of a 2-thread
window) could be Python between the kernel calls, or the kernels running slower in the loop than
alone (caches, the other thread). This probe runs the same window (the run's state at ``--at``,
as ``engine_kernels --from-run`` sets it up) with a copy of the engine's step loop
(``integrator._advance_steps``) that reads a monotonic clock (``clock_gettime`` through ctypes,
about 20 ns a call) around every kernel call, so each step's time is split into the pair kernel,
the per-particle kernel (``finish_step``) and the loop's own work; list rebuilds are timed in
Python around ``Simulation._rebuild``. The window is then run again from the same state by the
engine's own ``Simulation.step`` (the figure the throughput bench reports), and the two kernels
are timed alone on the final state (``engine_kernels.time_kernels``).

Prints one JSON line: ms per step of each part in the loop (mean and median over steps), the
engine's own ms per step, and the kernels alone.
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jsonl import emit  # noqa: E402
from engine_kernels import _run_state, time_kernels  # noqa: E402

from powderbed.engine.forces import blade_step, pair_forces  # noqa: E402
from powderbed.engine.integrator import (  # noqa: E402
    ENERGY_CHECK_EVERY,
    STATUS_DONE,
    STATUS_REBUILD,
    _move_blades,
    finish_step,
    kick_drift,
    list_near_wall_candidates,
)

_libc = ctypes.CDLL(None)
_clock_gettime = _libc.clock_gettime
_clock_gettime.argtypes = [ctypes.c_int, ctypes.c_void_p]
_clock_gettime.restype = ctypes.c_int
CLOCK_MONOTONIC = 1


@njit
def _now(ts):
    _clock_gettime(CLOCK_MONOTONIC, ts.ctypes.data)
    return ts[0] * 1_000_000_000 + ts[1]


@njit
def _timed_steps(n_steps, resume_after_drift, b, q, w, g, prm, cohesive, c, times, row0):
    """``integrator._advance_steps`` with a clock around each kernel: times[row0 + s] = (pair, finish,
    loop ns, listed pairs) of step s. Returns (status, steps completed)."""
    ts = np.zeros(2, dtype=np.int64)
    kin = b.kinematics
    dt = c.dt
    n_chunks = q.part_bounds.shape[0] - 1
    flags_out = np.zeros(n_chunks, dtype=np.int64)
    bad_out = np.zeros(n_chunks, dtype=np.int64)
    energy_out = np.zeros(n_chunks)
    worst_pair = np.zeros(q.bounds.shape[0] - 1)
    worst_wall = np.zeros(n_chunks)
    candidates = np.empty(kin.shape[0], dtype=np.int64)
    counts = np.zeros(n_chunks, dtype=np.int64)
    listed = False
    travel = 0.0
    if not resume_after_drift:
        kick_drift(b.velocities, b.omegas, b.force, b.torque, b.inv_mass, b.inv_inertia, dt, g.periodic, g.lo,
                   g.lengths, b.reference, c.half_skin, g.removal_lo, g.removal_hi, q.part_bounds, flags_out, kin)
        _move_blades(w.kind, w.geometry, w.velocity, dt)
        if flags_out.max() > 0:
            return STATUS_REBUILD, 0
    for step in range(n_steps):
        t0 = _now(ts)
        if not listed or travel > c.blade_travel:
            list_near_wall_candidates(b, q, w, g, cohesive, c, candidates, counts)
            listed = True
            travel = 0.0
        pair_forces(kin, q.row_start, q.neighbours, q.owner, q.spring, q.flags, q.radius_jkr, q.bounds, q.buf,
                    q.scratch, q.gathered, prm, cohesive, q.reach, dt, g.periodic, g.lengths, c.overlap_limit, worst_pair)
        t1 = _now(ts)
        start_next = step < n_steps - 1
        check_energy = (row0 + step + 1) % ENERGY_CHECK_EVERY == 0
        finish_step(b.velocities, b.omegas, kin, b.masses, b.inertia, b.inv_mass, b.inv_inertia, b.force, b.torque,
                    q.buf, q.spans, g.gravity, w.kind, w.geometry, w.velocity, w.cohesive, b.wall_spring,
                    b.wall_flags, b.wall_radius_jkr, prm, cohesive, q.reach, dt, dt, start_next, check_energy,
                    g.periodic, g.lo, g.lengths, b.reference, c.half_skin, g.removal_lo, g.removal_hi,
                    q.part_bounds, candidates, counts, worst_wall, bad_out, flags_out, energy_out)
        t2 = _now(ts)
        if bad_out.max() > 0:
            return 2, step + 1
        if max(worst_pair.max(), worst_wall.max()) > c.overlap_limit:
            return 3, step + 1
        rebuild = False
        if start_next:
            _move_blades(w.kind, w.geometry, w.velocity, dt)
            travel += blade_step(w.kind, w.velocity, dt)
            rebuild = flags_out.max() > 0
        t3 = _now(ts)
        times[row0 + step, 0] = t1 - t0
        times[row0 + step, 1] = t2 - t1
        times[row0 + step, 2] = t3 - t2
        times[row0 + step, 3] = q.neighbours.size
        if rebuild:
            return STATUS_REBUILD, step + 1
    return STATUS_DONE, n_steps


def profile_in_loop(sim, n_steps: int) -> dict:
    """Run ``n_steps`` of ``sim`` with the timed loop; returns per-step times (s) of each part."""
    numba.set_num_threads(sim.threads)
    sim._ensure_list()
    times = np.zeros((n_steps, 4), dtype=np.int64)
    rebuild_s = 0.0
    rebuilds = 0
    done = 0
    resume = False
    start = time.perf_counter()
    while done < n_steps:
        controls = sim._controls(np.inf)
        status, completed = _timed_steps(n_steps - done, resume, sim._p.bodies(), sim._list, sim._wall_set(),
                                         sim._domain(), sim._prm, sim._cohesive, controls, times, done)
        done += completed
        sim.step_count += completed
        # the positions live in kin during the loop (``advance`` copies them back at its end)
        sim._p.positions[...] = sim._p.kinematics[:, :3]
        if status == STATUS_REBUILD:
            t = time.perf_counter()
            sim._rebuild(sort=True)
            numba.set_num_threads(sim.threads)
            rebuild_s += time.perf_counter() - t
            rebuilds += 1
            resume = True
        elif status != STATUS_DONE:
            raise RuntimeError(f"the timed loop stopped with status {status} at step {done}")
        else:
            resume = False
    wall = time.perf_counter() - start
    sec = times[:, :3] / 1e9
    per_pair_ns = times[:, 0] / np.maximum(times[:, 3], 1)
    p10, p50, p90 = np.percentile(per_pair_ns, [10, 50, 90])
    return {"wall_s": wall, "rebuild_s": rebuild_s, "rebuilds": rebuilds,
            "pair_ms": 1e3 * float(sec[:, 0].mean()), "pair_ms_median": 1e3 * float(np.median(sec[:, 0])),
            "finish_ms": 1e3 * float(sec[:, 1].mean()), "finish_ms_median": 1e3 * float(np.median(sec[:, 1])),
            "loop_ms": 1e3 * float(sec[:, 2].mean()),
            "step_ms": 1e3 * wall / n_steps,
            # the pair kernel's speed over the window's steps: its spread is the machine's, the
            # work per pair barely changes from one step to the next
            "pair_ns_per_listed_pair_p10_p50_p90": [round(float(p10), 2), round(float(p50), 2), round(float(p90), 2)],
            "slow_step_share": float(np.mean(per_pair_ns > 1.2 * p10))}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path)
    ap.add_argument("--at", type=float, required=True, help="window start (simulated s)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=20, help="calls per round of the kernels timed alone")
    ap.add_argument("-o", "--output", type=Path, help="append the JSON line to this file")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps {args.steps} must be at least 1")

    sim = _run_state(args.layer_dir, args.at, args.threads)
    sim.threads = args.threads
    warm = profile_in_loop(sim, 5)  # compiles the timed loop
    del warm
    sim = _run_state(args.layer_dir, args.at, args.threads)
    sim.threads = args.threads
    n = len(sim._p)
    loop = profile_in_loop(sim, args.steps)

    engine = _run_state(args.layer_dir, args.at, args.threads)
    engine.threads = args.threads
    start = time.perf_counter()
    engine.step(args.steps)
    engine_ms = 1e3 * (time.perf_counter() - start) / args.steps

    alone = time_kernels(sim, args.threads, args.repeats, 3)
    record = {"layer": str(args.layer_dir), "at_s": args.at, "steps": args.steps, "threads": args.threads,
              "n_start": n, "n_end": len(sim._p), "in_loop": loop, "engine_step_ms": engine_ms,
              "engine_rebuilds": engine.rebuild_count,
              "alone_pair_ms": 1e3 * min(alone["pair_s"]), "alone_finish_ms": 1e3 * min(alone["finish_s"]),
              "listed_pairs_end": alone["listed_pairs"], "numba": numba.__version__}
    return emit(record, args.output)


if __name__ == "__main__":
    main()
