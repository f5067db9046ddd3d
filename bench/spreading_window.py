"""Wall time of one window of the quick spreading scenario, for before/after comparisons.

    python bench/spreading_window.py [--gamma-mJ 0.5] [--seed 1] [--until-s 0.05] [--threads 1]

Builds the quick preset's simulation at t = 0 (``scenarios.spreading.build_simulation``)
and steps it through deposition (0.03 s) and the first ``--until-s`` of the run with the
blade started at the end of deposition, timing deposition and the spreading part
separately. Uses only API that older versions have too, so the same script times two
checkouts in turn:

    PYTHONPATH=/path/to/old/src python bench/spreading_window.py   # before
    PYTHONPATH=src python bench/spreading_window.py                 # after

Prints one JSON line: steps, wall time per part, particle-steps per second, dt, removed.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import powderbed
from powderbed.config import preset
from powderbed.scenarios.spreading import build_simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gamma-mJ", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--until-s", type=float, default=0.05)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    cfg = preset("quick").with_updates({"seed": args.seed, "material.surface_energy_mJ_m2": args.gamma_mJ,
                                        "numerics.threads": args.threads})
    sim, blade = build_simulation(cfg, np.random.default_rng(cfg.seed))
    sim.step(10)  # compiled kernels loaded, first list built
    dt = sim.dt
    deposition_end = round(cfg.phases.deposition_s / dt)
    end = round(args.until_s / dt)
    parts = {}
    start, n_start, s0 = time.perf_counter(), sim.n_particles, sim.step_count
    sim.step(deposition_end - sim.step_count)
    parts["deposition"] = (time.perf_counter() - start, 0.5 * (n_start + sim.n_particles), sim.step_count - s0)
    sim.set_wall_velocity(blade, cfg.phases.blade_velocity_mm_s * 1e-3)
    start, n_start, s0 = time.perf_counter(), sim.n_particles, sim.step_count
    sim.step(end - sim.step_count)
    parts["spreading"] = (time.perf_counter() - start, 0.5 * (n_start + sim.n_particles), sim.step_count - s0)
    out = {"version_file": powderbed.__file__, "gamma_mJ_m2": args.gamma_mJ, "seed": args.seed, "dt_s": dt,
           "threads": args.threads, "removed": sim.removed_count, "rebuilds": sim.rebuild_count}
    for name, (wall, n, steps) in parts.items():
        out[f"{name}_wall_s"] = wall
        out[f"{name}_steps"] = steps
        out[f"{name}_particle_steps_per_s"] = n * steps / wall
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
