"""Time the engine's two per-step kernels alone on the settled bed (profile of issue 2).

    python bench/engine_kernels.py [--n 20000] [--threads T] [--cohesion] [--repeats 30] [--rounds 7]
    python bench/engine_kernels.py --from-run LAYER_DIR --at 0.4 [--gamma-mJ 0] [--threads T] [--walls] ...

Builds the settled bed of ``engine_throughput.py`` (cached in ``bench/.cache``), runs a
few steps, then times ``forces.pair_forces`` (all pair contacts into the per-thread
buffers) and ``integrator.finish_step`` (per particle: buffer sums, walls, kicks, drift)
called ``--repeats`` times in a compiled loop, ``--rounds`` times in turn. The state is
restored before every round, so each round times the same work. Prints one JSON line:
pair_ns_per_listed_pair, pair_ns_per_particle, particle_ns_per_particle (medians over the
rounds, and the minima), listed_pairs_per_particle, threads, n. The two kernels together
are a step of the real loop (``advance`` adds no per-step work of its own).

``--from-run`` times the kernels on a spreading run's state instead (as
``bench/spreading_throughput.py`` sets up its windows: the snapshot at ``--at`` s, or the nearest
earlier one stepped there, then 200 steps); ``--gamma-mJ`` runs them with another surface energy
on that state (e.g. the dry, vectorised law on a cohesive run's bonded heap: the same pairs, the
other loop). The line then also gives the share of listed pairs in contact. ``--walls`` adds the
walls' part of the per-particle kernel, each wall's alone (its time with that wall only, less its
time with none, in the same rounds) and each wall's contacts.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent))

from engine_throughput import DT, SURFACE_ENERGY  # noqa: E402
from settled_bed import settled_bed  # noqa: E402

from powderbed import Material  # noqa: E402
from powderbed.engine import PlaneWall, Simulation  # noqa: E402
from powderbed.engine.forces import pair_forces  # noqa: E402
from powderbed.engine.integrator import finish_step  # noqa: E402
from powderbed.engine.walls import KIND_PLANE, wall_contact  # noqa: E402


@njit
def _repeat_pairs(k, args):
    for _ in range(k):
        pair_forces(*args)


@njit
def _repeat_finish(k, args):
    for _ in range(k):
        finish_step(*args)


def time_kernels(sim: Simulation, threads: int, repeats: int, rounds: int, walls: bool = False,
                 each_wall: bool = False) -> dict:
    """Time ``pair_forces`` and ``finish_step`` on the current state of ``sim`` (a profile, not an API use).

    Each of ``rounds`` rounds calls each kernel ``repeats`` times in a compiled loop, from the same
    state (restored before every round). Returns n, listed_pairs and the seconds per call of each
    round: pair_s, finish_s and, with ``walls``, finish_no_walls_s (``finish_step`` with no wall,
    so finish_s - finish_no_walls_s is the walls' share). With ``each_wall`` also
    finish_wall_<k>_s: ``finish_step`` with wall k alone (its history copied, so the run's own
    arrays are not touched), so that finish_wall_k_s - finish_no_walls_s is wall k's share.
    """
    sim.step(0)
    sim._ensure_list()
    numba.set_num_threads(threads)
    lst, p = sim._list, sim._p  # the kernels' own arrays
    dt = sim.dt
    n, listed = len(p), int(lst.neighbours.size)
    n_chunks = lst.part_bounds.shape[0] - 1
    pair_args = (p.kinematics, lst.row_start, lst.neighbours, lst.owner, lst.spring, lst.flags,
                 lst.radius_jkr, lst.bounds, lst.buf, lst.scratch, lst.gathered, sim._prm, sim._cohesive, lst.reach,
                 dt, sim._box.periodic, sim._box.lengths, sim.max_overlap_fraction, np.zeros(lst.bounds.size - 1))

    # the particles that may be near a wall, as the engine lists them (for every wall; a superset for one)
    candidates = sim._wall_candidates()

    def finish_args(wall_kind, wall_geometry, wall_velocity, wall_cohesive):
        return (p.velocities, p.omegas, p.kinematics, p.masses, p.inertia, p.inv_mass, p.inv_inertia, p.force,
                p.torque, lst.buf, lst.spans, sim._gravity, wall_kind, wall_geometry, wall_velocity,
                wall_cohesive, p.wall_spring, p.wall_flags, p.wall_radius_jkr, sim._prm, sim._cohesive, lst.reach,
                dt, dt, True, False, sim._box.periodic, sim._box.lo, sim._box.lengths, p.reference,
                0.5 * sim._skin, sim._removal_lo, sim._removal_hi, lst.part_bounds, *candidates, np.zeros(n_chunks),
                np.zeros(n_chunks, np.int64), np.zeros(n_chunks, np.int64), np.zeros(n_chunks))

    with_walls = finish_args(sim._wall_kind, sim._wall_geometry, sim._wall_velocity, sim._wall_cohesive())
    no_walls = finish_args(sim._wall_kind[:0], sim._wall_geometry[:0], sim._wall_velocity[:0],
                           sim._wall_cohesive()[:0])
    walls = walls or each_wall
    n_walls = len(sim._wall_kind) if each_wall else 0

    def one_wall(k):
        # contiguous copies of wall k's history (a strided view would compile another finish_step)
        args = list(finish_args(sim._wall_kind[k:k + 1].copy(), sim._wall_geometry[k:k + 1].copy(),
                                sim._wall_velocity[k:k + 1].copy(), sim._wall_cohesive()[k:k + 1].copy()))
        args[16] = np.ascontiguousarray(p.wall_spring[:, k:k + 1])
        args[17] = np.ascontiguousarray(p.wall_flags[:, k:k + 1])
        args[18] = np.ascontiguousarray(p.wall_radius_jkr[:, k:k + 1])
        return tuple(args)
    state = [a for a in (p.kinematics, p.velocities, p.omegas, p.wall_spring, p.wall_flags, p.wall_radius_jkr,
                         lst.spring, lst.flags, lst.radius_jkr, lst.buf)]
    saved = [a.copy() for a in state]

    def restore():
        for a, s in zip(state, saved):
            a[...] = s

    _repeat_pairs(1, pair_args)
    _repeat_finish(1, with_walls)
    if walls:
        _repeat_finish(1, no_walls)
    for k in range(n_walls):
        restore()
        _repeat_finish(1, one_wall(k))
    out = {"n": n, "listed_pairs": listed, "pair_s": [], "finish_s": [], "finish_no_walls_s": [],
           **{f"finish_wall_{k}_s": [] for k in range(n_walls)}}
    for _ in range(rounds):
        turns = [("pair_s", _repeat_pairs, lambda: pair_args), ("finish_s", _repeat_finish, lambda: with_walls)]
        if walls:
            turns.append(("finish_no_walls_s", _repeat_finish, lambda: no_walls))
        turns += [(f"finish_wall_{k}_s", _repeat_finish, lambda k=k: one_wall(k)) for k in range(n_walls)]
        for key, kernel, make_args in turns:
            restore()
            args = make_args()
            start = time.perf_counter()
            kernel(repeats, args)
            out[key].append((time.perf_counter() - start) / repeats)
    restore()
    if not walls:
        del out["finish_no_walls_s"]
    return out


def _run_state(layer_dir: Path, at: float, threads: int) -> Simulation:
    """The run's state at ``at`` s (spreading_throughput's window set-up), 200 steps on."""
    import spreading_throughput as st

    from powderbed.config import load_config
    from powderbed.scenarios.spreading import generate_powder, time_step

    cfg = load_config(layer_dir / "config.toml")
    dt = time_step(cfg, generate_powder(cfg, np.random.default_rng(cfg.seed))[0])
    *state, step = st.window_state(cfg, layer_dir, st._snapshots(layer_dir), at, dt, threads)
    sim = st.build_native(cfg, state, dt, step * dt, threads)
    sim.step(200)
    return sim


def _contact_share(sim: Simulation) -> float:
    """Share of the listed pairs whose spheres overlap."""
    lst, kin = sim._list, sim._p.kinematics
    d = kin[lst.owner, :3] - kin[lst.neighbours, :3]
    lengths = sim._box.lengths
    for axis in range(3):
        if sim._box.periodic[axis]:
            d[:, axis] -= lengths[axis] * np.round(d[:, axis] / lengths[axis])
    gap = np.sqrt((d * d).sum(axis=1)) - kin[lst.owner, 3] - kin[lst.neighbours, 3]
    return float((gap < 0).mean()) if gap.size else 0.0


def _wall_split(sim: Simulation, timing: dict) -> dict:
    """The walls' part of ``finish_step`` (ns per particle, medians over the rounds), each wall alone, and
    each wall's contacts (particles overlapping it) and particles within the interaction reach of it."""
    n = timing["n"]
    none = statistics.median(timing["finish_no_walls_s"])
    kin = sim._p.kinematics
    out = {"particle_ns_no_walls": round(none / n * 1e9, 2),
           "walls_ns_per_particle": round((statistics.median(timing["finish_s"]) - none) / n * 1e9, 2)}
    for k in range(len(sim._wall_kind)):
        alone = statistics.median(timing[f"finish_wall_{k}_s"])
        overlap = np.array([wall_contact(sim._wall_kind[k], sim._wall_geometry[k], x, y, z, r)[0]
                            for x, y, z, r in kin[:, :4]])
        name = f"wall_{k}_{'plane' if sim._wall_kind[k] == KIND_PLANE else 'blade'}"
        out[f"{name}_ns_per_particle"] = round((alone - none) / n * 1e9, 2)
        out[f"{name}_contacts"] = int((overlap > 0).sum())
        out[f"{name}_within_reach"] = int((overlap > -sim._list.reach).sum())
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="number of particles (default 20000)")
    ap.add_argument("--threads", type=int, default=1, help="threads (default 1)")
    ap.add_argument("--cohesion", action="store_true", help="JKR + van der Waals (gamma = 0.1 mJ/m^2)")
    ap.add_argument("--repeats", type=int, default=30, help="kernel calls per timed round (default 30)")
    ap.add_argument("--rounds", type=int, default=7, help="timed rounds (default 7)")
    ap.add_argument("--seed", type=int, default=1, help="PSD sample seed of the bed")
    ap.add_argument("--from-run", type=Path, help="a layer directory of a spreading run with snapshots")
    ap.add_argument("--at", type=float, default=0.4, help="with --from-run: simulated time of the state (s)")
    ap.add_argument("--gamma-mJ", type=float, help="with --from-run: surface energy to time instead of the run's")
    ap.add_argument("--walls", action="store_true",
                    help="also split the per-particle kernel's time by wall (each wall alone, and none)")
    args = ap.parse_args(argv)
    for name in ("n", "threads", "repeats", "rounds"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1")
    extra = {}
    if args.from_run is not None:
        sim = _run_state(args.from_run, args.at, args.threads)
        if args.gamma_mJ is not None:
            sim.set_surface_energy(args.gamma_mJ * 1e-3)
        sim._ensure_list()
        extra = {"from_run": str(args.from_run), "at_s": args.at,
                 "surface_energy_mJ_m2": sim.material.surface_energy * 1e3,
                 "listed_pairs_in_contact": round(_contact_share(sim), 3)}
        args.cohesion = sim.material.surface_energy > 0
    else:
        positions, radii, lo, hi = settled_bed(args.n, args.seed, args.threads)
        sim = Simulation(Material(surface_energy=SURFACE_ENERGY if args.cohesion else 0.0), box_lo=lo, box_hi=hi,
                         periodic=(True, True, False), dt=DT, threads=args.threads)
        sim.add_wall(PlaneWall(z=0.0))
        sim.add_particles(positions, radii)
        sim.step(20)
    timing = time_kernels(sim, args.threads, args.repeats, args.rounds, walls=args.walls, each_wall=args.walls)
    n, listed = timing["n"], timing["listed_pairs"]
    pair_s, finish_s = timing["pair_s"], timing["finish_s"]
    pair, finish = statistics.median(pair_s), statistics.median(finish_s)
    result = {"n": n, "threads": args.threads, "cohesive": bool(args.cohesion),
              "listed_pairs_per_particle": round(listed / n, 3),
              "pair_ns_per_listed_pair": round(pair / listed * 1e9, 2),
              "pair_ns_per_particle": round(pair / n * 1e9, 2),
              "particle_ns_per_particle": round(finish / n * 1e9, 2),
              "min_pair_ns_per_listed_pair": round(min(pair_s) / listed * 1e9, 2),
              "min_particle_ns_per_particle": round(min(finish_s) / n * 1e9, 2),
              "kernels_particle_steps_per_s": round(n / (pair + finish)),
              "rounds": args.rounds, "repeats": args.repeats, "threading_layer": numba.threading_layer(), **extra}
    if args.walls:
        result.update(_wall_split(sim, timing))
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
