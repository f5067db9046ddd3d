"""The pair kernel on a frozen state and in real steps: why the kernels timed alone ran fast (issue 12).

    python bench/frozen_state.py LAYER_DIR --at 0.1 [--threads 1] [--rounds 8] [--gamma-mJ G] [-o out.jsonl]

``bench/engine_kernels.time_kernels`` calls the pair kernel again and again on one state; in a run
the per-particle kernel moves the particles between two calls. From the run's state at ``--at``
(``engine_kernels --from-run``'s set-up) each round times 40 calls of ``forces.pair_forces``
(median of calls 4-40; a monotonic clock around each call, as ``bench/inloop_profile.py``):

- ``alone``: pair kernel only, the state frozen;
- ``real``: each call followed by ``integrator.finish_step`` with its kick and drift (a real step);
- ``positions_frozen``: a real step, then the positions put back (the velocities move on);
- ``velocities_frozen``: a real step, then the velocities and spins put back (the positions move on).

Every case starts from the same state (restored before each). Prints one JSON line with every
round's figure (ms per call) and the medians; ``--gamma-mJ`` runs the kernels with another surface
energy on the same state (0: the dry law on the cohesive run's heap).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numba
import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jsonl import emit  # noqa: E402
from engine_kernels import _run_state  # noqa: E402
from inloop_profile import _now  # noqa: E402

from powderbed.engine.forces import pair_forces  # noqa: E402
from powderbed.engine.integrator import finish_step  # noqa: E402

CASES = ("alone", "real", "positions_frozen", "velocities_frozen")
CALLS = 40
SKIPPED = 3  # calls left out of each round's median (the first after a restore)


@njit
def _calls(k, pair_args, finish_args, case, out, kin, kin0):
    ts = np.zeros(2, np.int64)
    for r in range(k):
        t0 = _now(ts)
        pair_forces(*pair_args)
        out[r] = _now(ts) - t0
        if case == 0:
            continue
        finish_step(*finish_args)
        if case == 2:
            for i in range(kin.shape[0]):
                for d in range(3):
                    kin[i, d] = kin0[i, d]
        elif case == 3:
            for i in range(kin.shape[0]):
                for d in range(4, 10):
                    kin[i, d] = kin0[i, d]


def measure(sim, threads: int, rounds: int) -> dict:
    """Milliseconds per pair-kernel call of each case (every round) on ``sim``'s current state."""
    sim.step(0)
    sim._ensure_list()  # a profile, not an API use
    numba.set_num_threads(threads)
    lst, p, dt = sim._list, sim._p, sim.dt
    n_chunks = lst.part_bounds.shape[0] - 1
    pair_args = (p.kinematics, lst.row_start, lst.neighbours, lst.owner, lst.spring, lst.flags, lst.radius_jkr,
                 lst.bounds, lst.buf, lst.scratch, lst.gathered, sim._prm, sim._cohesive, lst.reach, dt,
                 sim._box.periodic, sim._box.lengths, sim.max_overlap_fraction, np.zeros(lst.bounds.size - 1))
    finish_args = (p.velocities, p.omegas, p.kinematics, p.masses, p.inertia, p.inv_mass, p.inv_inertia, p.force,
                   p.torque, lst.buf, lst.spans, sim._gravity, sim._wall_kind, sim._wall_geometry,
                   sim._wall_velocity, sim._wall_cohesive(), p.wall_spring, p.wall_flags, p.wall_radius_jkr,
                   sim._prm, sim._cohesive, lst.reach, dt, dt, True, False, sim._box.periodic, sim._box.lo,
                   sim._box.lengths, p.reference, 0.5 * sim._skin, sim._removal_lo, sim._removal_hi,
                   lst.part_bounds, *sim._wall_candidates(), np.zeros(n_chunks), np.zeros(n_chunks, np.int64),
                   np.zeros(n_chunks, np.int64),
                   np.zeros(n_chunks))
    state = [p.kinematics, p.velocities, p.omegas, lst.spring, lst.flags, lst.radius_jkr, lst.buf, p.wall_spring,
             p.wall_flags, p.wall_radius_jkr, p.force, p.torque]
    saved = [a.copy() for a in state]
    kin0 = saved[0]
    out = np.zeros(CALLS, np.int64)
    ms = {case: [] for case in CASES}
    for _ in range(rounds):
        for number, case in enumerate(CASES):
            for a, s in zip(state, saved):
                a[...] = s
            _calls(CALLS, pair_args, finish_args, number, out, p.kinematics, kin0)
            ms[case].append(round(float(np.median(out[SKIPPED:])) / 1e6, 4))
    for a, s in zip(state, saved):
        a[...] = s
    return ms


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path)
    ap.add_argument("--at", type=float, required=True, help="simulated time of the state (s)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--gamma-mJ", type=float, help="surface energy for the kernels (mJ/m^2), default the run's")
    ap.add_argument("-o", "--output", type=Path, help="append the JSON line to this file")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.threads < 1:
        ap.error("--rounds and --threads must be at least 1")
    sim = _run_state(args.layer_dir, args.at, args.threads)
    sim.threads = args.threads
    if args.gamma_mJ is not None:
        sim.set_surface_energy(args.gamma_mJ * 1e-3)
    ms = measure(sim, args.threads, args.rounds)
    record = {"layer": str(args.layer_dir), "at_s": args.at, "threads": args.threads, "n": sim.n_particles,
              "listed_pairs": int(sim._list.neighbours.size), "cohesive": bool(sim._cohesive),
              "ms_per_call": ms, "median_ms": {k: statistics.median(v) for k, v in ms.items()}}
    return emit(record, args.output)


if __name__ == "__main__":
    main()
