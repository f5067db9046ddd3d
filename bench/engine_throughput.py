"""Engine throughput on the settled bed (issue 2), optionally against LAMMPS.

    python bench/engine_throughput.py [--n 20000] [--steps 20000] [--cohesion | --no-cohesion]
                                      [--threads T] [--peer lammps] [--rounds R]

Prints one JSON line per case (engine, n, steps, wall_s, particle_steps_per_s,
contacts_per_particle, threads, cpu_s (process CPU time, a guide when the machine is
shared), ...); with ``--peer lammps`` also the LAMMPS line of the same bed and a line with
"ratio_vs_lammps" (of the totals), "round_ratios" and "median_round_ratio". With the peer
the timed steps are split into ``--rounds`` (default 4) and the engines take turns round by
round: on a shared (virtual) machine whose speed drifts by 20-30 % over seconds, turns
give both engines the same conditions; the figures of each round are in the lines too.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from settled_bed import settled_bed  # noqa: E402

from powderbed import Material  # noqa: E402
from powderbed.engine import PlaneWall, Simulation  # noqa: E402

DT = 2e-7  # s
SURFACE_ENERGY = 1e-4  # J/m^2 (0.1 mJ/m^2)
WARMUP_STEPS = 200  # also warms caches and branch history before the first timed round


class PowderbedBed:
    """The settled bed in powderbed, stepped in timed rounds (the bed keeps settling on)."""

    def __init__(self, positions, radii, box_lo, box_hi, cohesive: bool, threads: int):
        material = Material(surface_energy=SURFACE_ENERGY if cohesive else 0.0)
        self.cohesive, self.threads = cohesive, threads
        self.sim = Simulation(material, box_lo=box_lo, box_hi=box_hi, periodic=(True, True, False), dt=DT,
                              threads=threads)
        self.sim.add_wall(PlaneWall(z=0.0))
        self.sim.add_particles(positions, radii)
        self.sim.step(WARMUP_STEPS)  # loads the compiled kernels and builds the first list
        self.rounds: list[dict] = []

    def run_round(self, steps: int) -> dict:
        sim = self.sim
        rebuilds = sim.rebuild_count
        start, cpu_start = time.perf_counter(), time.process_time()
        sim.step(steps)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        result = {"steps": steps, "wall_s": wall, "cpu_s": cpu, "rebuilds": sim.rebuild_count - rebuilds,
                  "particle_steps_per_s": sim.n_particles * steps / wall}
        self.rounds.append(result)
        return result

    def summary(self) -> dict:
        sim = self.sim
        steps = sum(r["steps"] for r in self.rounds)
        wall = sum(r["wall_s"] for r in self.rounds)
        return {"engine": "powderbed", "n": sim.n_particles, "steps": steps, "wall_s": round(wall, 4),
                "particle_steps_per_s": sim.n_particles * steps / wall,
                "contacts_per_particle": round(sim.contacts_per_particle(), 4), "threads": self.threads,
                "cpu_s": round(sum(r["cpu_s"] for r in self.rounds), 4), "cohesive": self.cohesive, "dt": DT,
                "rebuilds": sum(r["rebuilds"] for r in self.rounds), "rounds": len(self.rounds),
                "round_particle_steps_per_s": [round(r["particle_steps_per_s"]) for r in self.rounds],
                "threading_layer": numba.threading_layer()}


def lammps_summary(rounds: list[dict]) -> dict:
    """One LAMMPS line from its rounds (each a fresh run of the same bed, setup not timed)."""
    out = dict(rounds[-1])
    out["steps"] = sum(r["steps"] for r in rounds)
    out["wall_s"] = round(sum(r["wall_s"] for r in rounds), 4)
    out["particle_steps_per_s"] = out["n"] * out["steps"] / out["wall_s"]
    out["rounds"] = len(rounds)
    out["round_particle_steps_per_s"] = [round(r["particle_steps_per_s"]) for r in rounds]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=20000, help="number of particles (default 20000)")
    parser.add_argument("--steps", type=int, default=20000, help="timed steps (default 20000)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--cohesion", dest="cases", action="store_const", const=[True],
                       help="only the cohesive case (gamma = 0.1 mJ/m^2)")
    group.add_argument("--no-cohesion", dest="cases", action="store_const", const=[False],
                       help="only the non-cohesive case")
    parser.add_argument("--threads", type=int, default=numba.config.NUMBA_NUM_THREADS,
                        help="threads (and LAMMPS MPI ranks); default all cores")
    parser.add_argument("--peer", choices=["lammps"], default=None, help="also run the same bed in LAMMPS")
    parser.add_argument("--seed", type=int, default=1, help="PSD sample seed of the bed")
    parser.add_argument("--rounds", type=int, default=None,
                        help="split the timed steps into this many rounds; with --peer the two engines take turns "
                             "round by round (default 4 with --peer, else 1)")
    args = parser.parse_args(argv)
    if args.n < 100 or args.steps < 1:
        parser.error("--n must be >= 100 and --steps >= 1")
    if args.rounds is None:
        args.rounds = 4 if args.peer else 1
    if not 1 <= args.rounds <= args.steps:
        parser.error(f"--rounds must be 1..--steps ({args.steps})")
    if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
        parser.error(f"--threads must be 1..{numba.config.NUMBA_NUM_THREADS}")
    cases = args.cases if args.cases is not None else [False, True]
    peer = None
    if args.peer == "lammps":
        try:
            from peer_lammps import run_lammps_bed
        except ImportError as exc:
            print(f"--peer lammps: cannot import run_lammps_bed from bench/peer_lammps.py ({exc}); "
                  f"install the LAMMPS extra (pip install lammps mpich) or run without --peer", file=sys.stderr)
            return 2
        peer = run_lammps_bed
    positions, radii, box_lo, box_hi = settled_bed(args.n, args.seed, args.threads,
                                                   log=lambda m: print(m, file=sys.stderr))
    for cohesive in cases:
        bed = PowderbedBed(positions, radii, box_lo, box_hi, cohesive, args.threads)
        material = Material(surface_energy=SURFACE_ENERGY if cohesive else 0.0)
        per_round = [args.steps // args.rounds + (1 if k < args.steps % args.rounds else 0) for k in range(args.rounds)]
        theirs_rounds = []
        for steps in per_round:
            # the engines take turns, so a slow spell of a shared machine hits both alike
            bed.run_round(steps)
            if peer is not None:
                theirs_rounds.append(peer(positions, radii, box_lo, box_hi, material, DT, steps, cohesive,
                                          args.threads))
        ours = bed.summary()
        print(json.dumps(ours), flush=True)
        if peer is not None:
            theirs = lammps_summary(theirs_rounds)
            print(json.dumps(theirs), flush=True)
            ratio = ours["particle_steps_per_s"] / theirs["particle_steps_per_s"]
            round_ratios = [a["particle_steps_per_s"] / b["particle_steps_per_s"]
                            for a, b in zip(bed.rounds, theirs_rounds)]
            print(json.dumps({"cohesive": cohesive, "threads": args.threads, "ratio_vs_lammps": round(ratio, 3),
                              "round_ratios": [round(r, 3) for r in round_ratios],
                              "median_round_ratio": round(float(np.median(round_ratios)), 3)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
