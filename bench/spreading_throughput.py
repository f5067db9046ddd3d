"""Throughput of the spreading scenario itself, phase by phase: native engine vs LAMMPS (issue 12).

    python bench/spreading_throughput.py LAYER_DIR [--at 0.01 0.1 0.4 0.9 1.3] [--steps 2000]
        [--threads 1] [--rounds 2] [--no-peer] [-o results.jsonl]

LAYER_DIR is one layer of a reference-scale run that took snapshots, e.g. a layer of
``powderbed study bench/studies/reference_w025_s1.toml -o runs/reference_w025_s1`` (a study
takes a snapshot every 0.1 s by default): ``runs/reference_w025_s1/layers/g0.5_s1``.

For every window start ``--at`` (simulated s) the state is the run's snapshot at that time;
where none was taken, the nearest earlier one (or the run's exact initial powder, regenerated
from its seed) is stepped there by the native engine, untimed. From that state both engines
then run ``--steps`` steps with the run's config, dt and walls (the blade where the schedule
puts it), taking turns (native, LAMMPS, native, LAMMPS, ...) for ``--rounds`` rounds, on the
same number of cores (``--threads`` numba threads vs as many MPI ranks). Both start without
tangential contact history (a snapshot holds none), so both do the same work.

Printed per window and engine, as JSON lines: particle-steps/s (median over the rounds),
list rebuilds per 1000 steps, the CPU time spent in the operating system per second of the window (native:
``system_cpu_s_per_wall_s``, all threads; with TBB mostly the waking of the worker thread for each parallel
region) and the page faults, and where the time goes:

- native: rebuilds (timed around the engine's list rebuild), the pair kernel and the
  per-particle kernel as timed inside the step loop (the last round runs the window with
  ``bench/inloop_profile.py``'s timed copy of the loop, bit-identical to the engine's), the
  walls' part of the per-particle kernel (its share with and without walls,
  ``bench/engine_kernels.time_kernels`` on the window's final state), and the rest (Python
  between kernel calls, the loop's own checks); ``pair_kernel_alone_over_in_loop`` is the pair
  kernel timed alone on that final state over its time in the loop (below 1 on a cohesive state,
  where a frozen state spares it the tangential spring's rescale: docs/engine.md, "In the loop");
- LAMMPS, twice: ``lammps`` is the backend's deck (atom types by radius class, eta_0 per class
  pair, SPEC physics), ``lammps_1type`` the same with one atom type (one eta_0 for all pairs,
  the fastest LAMMPS setting, as the settled-bed peer); each with its own timing breakdown (Pair, Neigh, Comm, Modify = walls + integration + gravity,
  Output, Other) and "Neighbor list builds".

A final line gives the ratio native / LAMMPS per window (of the medians over the rounds), the same ratio
round by round (each round's native turn over the LAMMPS turn that followed it, within the same minute or
two) with its median, which a drift of the machine's speed over the rounds affects less, and the extrapolated wall time of a
whole layer of the source run and of a full-width ``reference`` layer (W = 1 mm, the same
particle-steps per unit width): sum over windows of the particle-steps of the part of the
source run's log.csv that the window represents, divided by the window's throughput.
Windows are assigned to the parts of the run by the midpoints between window starts.

A LAMMPS window starts without contact history, like the native one. LAMMPS's JKR law is not
SPEC's (docs/lammps.md), so a heap bonded by the native law is not exactly at rest in LAMMPS:
check that the kinetic energy each LAMMPS line records at the window's start and end stays
small (from the reference run's 0.4 s snapshot at gamma = 0.5: 3.8e-11 -> 4.8e-11 J).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import resource
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from engine_kernels import time_kernels  # noqa: E402
from inloop_profile import profile_in_loop  # noqa: E402

import powderbed  # noqa: E402
from powderbed.config import load_config  # noqa: E402
from powderbed.engine import Simulation  # noqa: E402
from powderbed.io import read_frame  # noqa: E402
from powderbed.lammps.datafile import write_sphere_data  # noqa: E402
from powderbed.lammps.deck import DATA_FILE, DECK_FILE, Phase, build_deck, plan_from_config  # noqa: E402
from powderbed.lammps.model import radius_classes  # noqa: E402
from powderbed.lammps.runtime import run_lammps  # noqa: E402
from powderbed.scenarios.spreading import generate_powder, simulation_at, time_step  # noqa: E402
from powderbed.threading_layer import active_layer  # noqa: E402

#: LAMMPS timing-breakdown rows (section name, share of the loop time in %)
_BREAKDOWN = re.compile(r"^(Pair|Neigh|Comm|Modify|Output|Other)\s*\|.*\|\s*([0-9.]+)\s*$")
_BUILDS = re.compile(r"^Neighbor list builds\s*=\s*(\d+)")
#: width of the full reference layer (m)
REFERENCE_WIDTH = 1e-3


def _snapshots(layer_dir: Path) -> list[tuple[float, Path]]:
    out = []
    for path in sorted((layer_dir / "snapshots").glob("snapshot_*.h5")):
        out.append((float(read_frame(path).time), path))
    return out


def _phase(cfg, t: float) -> str:
    if t < cfg.phases.deposition_s:
        return "deposition"
    return "spreading" if t < cfg.spreading_end_s() else "relaxation"


def build_native(cfg, frame_or_powder, dt: float, time_s: float, threads: int,
                 chunks_per_thread: int = 1) -> Simulation:
    """The scenario's Simulation holding the given particles at ``time_s`` (blade where the schedule puts it)."""
    positions, radii, velocities, spins = frame_or_powder
    sim, _ = simulation_at(cfg.with_updates({"numerics.threads": threads}), radii, positions, dt, time_s,
                           velocities, spins)
    sim.chunks_per_thread = chunks_per_thread
    return sim


def window_state(cfg, layer_dir: Path, snapshots, t: float, dt: float, threads: int):
    """(positions, radii, velocities, spins, start step) of the run at time ``t`` (s)."""
    step = round(t / dt)
    earlier = [(ts, p) for ts, p in snapshots if round(ts / dt) <= step]
    if earlier:
        ts, path = earlier[-1]
        frame = read_frame(path)
        state = (frame.positions, frame.radii, frame.velocities, frame.angular_velocities)
        start = round(ts / dt)
    else:
        radii, positions = generate_powder(cfg, np.random.default_rng(cfg.seed))
        state, start = (positions, radii, None, None), 0
    if start == step:
        return (*state, step)
    if _phase(cfg, start * dt) != _phase(cfg, t):
        raise SystemExit(f"no snapshot of {layer_dir} in the phase of t = {t} s to start from; choose another --at")
    sim = build_native(cfg, state, dt, start * dt, threads)
    sim.step(step - start)
    return sim.positions, sim.radii, sim.velocities, sim.angular_velocities, step


def native_window(cfg, state, dt: float, step: int, steps: int, threads: int, kernels: bool,
                  chunks_per_thread: int = 1) -> dict:
    positions, radii, velocities, spins = state
    sim = build_native(cfg, (positions, radii, velocities, spins), dt, step * dt, threads, chunks_per_thread)
    sim.step(1)  # the first list, untimed (LAMMPS's setup is untimed too)
    rebuilds0, n0 = sim.rebuild_count, sim.n_particles
    loop = None
    if kernels:  # compile the timed loop outside the window (it cannot be cached: it calls a C clock)
        spare = build_native(cfg, (positions, radii, velocities, spins), dt, step * dt, threads, chunks_per_thread)
        profile_in_loop(spare, 1)
    usage0 = resource.getrusage(resource.RUSAGE_SELF)
    start = time.perf_counter()
    if kernels:
        # the same steps (bit-identical, tests/study/test_inloop_profile.py) with a clock around
        # each kernel call: the kernels' own time inside the loop
        loop = profile_in_loop(sim, steps)
    else:
        sim.step(steps)
    wall = time.perf_counter() - start
    usage1 = resource.getrusage(resource.RUSAGE_SELF)
    n_mean = 0.5 * (n0 + sim.n_particles)
    out = {"engine": "native", "wall_s": wall, "particle_steps_per_s": n_mean * steps / wall,
           "rebuilds_per_1000_steps": 1000.0 * (sim.rebuild_count - rebuilds0) / steps,
           "n_particles": n_mean, "removed": sim.removed_count, "threading_layer": active_layer(),
           # CPU time of all the process's threads in the operating system (waking and parking the
           # worker threads, page faults) per second of the window's wall time, and the page faults
           "system_cpu_s_per_wall_s": round((usage1.ru_stime - usage0.ru_stime) / wall, 4),
           "minor_page_faults_per_1000_steps": round(1000.0 * (usage1.ru_minflt - usage0.ru_minflt) / steps, 1)}
    if kernels:
        # The pair and per-particle kernels as timed in the loop. Timed alone on the final state
        # (a frozen state, called again and again), the walls' part of the per-particle kernel is
        # the difference with and without walls; that fraction splits the in-loop time. The pair
        # kernel alone is faster than in the loop on a cohesive state (docs/engine.md, "In the
        # loop"): its ratio is recorded.
        t = time_kernels(sim, threads, repeats=20, rounds=3, walls=True)
        pair_alone, finish_alone = statistics.median(t["pair_s"]), statistics.median(t["finish_s"])
        wall_fraction = max(0.0, finish_alone - statistics.median(t["finish_no_walls_s"])) / finish_alone
        pair, finish = loop["pair_ms"] * 1e-3, loop["finish_ms"] * 1e-3
        shares = {"rebuild": loop["rebuild_s"] / wall, "pair_kernel": pair * steps / wall,
                  "particle_kernel": finish * (1.0 - wall_fraction) * steps / wall,
                  "walls": finish * wall_fraction * steps / wall}
        shares["python_and_other"] = 1.0 - sum(shares.values())
        out["time_share"] = {k: round(v, 4) for k, v in shares.items()}
        out["pair_kernel_alone_over_in_loop"] = round(pair_alone / pair, 3)
        out["listed_pairs_per_particle"] = round(t["listed_pairs"] / t["n"], 2)
    return out


def lammps_window(cfg, state, dt: float, step: int, steps: int, ranks: int, one_type: bool = False) -> dict:
    """The window in LAMMPS with the backend's deck; ``one_type``: a single atom type (one eta_0,
    calibrated on the median pair, as the settled-bed peer of engine_throughput.py), the fastest
    LAMMPS setting but not the same damping physics."""
    positions, radii, velocities, spins = state
    plan = plan_from_config(cfg, radii, dt)
    plan = replace(plan, phases=(Phase(_phase(cfg, step * dt), step + steps),), log_every=steps,
                   checkpoint_every=2**30, snapshot_every=0)
    if one_type:
        plan = replace(plan, classes=radius_classes(plan.material, float(radii.min()), float(radii.max()),
                                                    tolerance=math.inf))
    with tempfile.TemporaryDirectory(prefix="powderbed-spreading-bench-") as tmp:
        work = Path(tmp)
        (work / "lammps").mkdir()
        lo, hi = plan.box()
        write_sphere_data(work / DATA_FILE, positions, radii, plan.material.density, lo, hi,
                          velocities=velocities if velocities is not None else np.zeros_like(positions),
                          angular_velocities=spins, types=plan.classes.type_of(radii), n_types=plan.classes.n)
        deck = build_deck(plan, start_step=step, provenance="spreading_throughput bench")
        deck = _region_from_its_current_place(deck, plan, step * dt)
        # a handful of atoms of a snapshot that lie near the floor's edge leave LAMMPS's box (the floor
        # is an infinite plane there, the native substrate ends at x = 0): count them, do not stop
        (work / DECK_FILE).write_text(deck.replace("thermo_modify norm no lost error", "thermo_modify norm no lost ignore"))
        shares, builds, atoms, kinetic = {}, [0], [], []

        def scan(line: str) -> None:
            line = line.strip()
            m = _BREAKDOWN.match(line)
            if m:
                shares[m.group(1).lower()] = float(m.group(2)) / 100.0
            m = _BUILDS.match(line)
            if m:
                builds[0] = int(m.group(1))
            fields = line.split()
            if len(fields) == 6 and fields[0].isdigit():
                atoms.append(int(fields[2]))
                kinetic.append(float(fields[3]))

        result = run_lammps(DECK_FILE, ranks=ranks, cwd=work, log_file="lammps/log.lammps", on_line=scan)
    wall = result.loop_times_s[-1]
    n_mean = 0.5 * (atoms[0] + atoms[-1]) if atoms else float(len(radii))
    return {"engine": "lammps_1type" if one_type else "lammps", "wall_s": wall, "particle_steps_per_s": n_mean * steps / wall,
            "rebuilds_per_1000_steps": 1000.0 * builds[0] / steps, "n_particles": n_mean,
            "time_share": shares, "types": plan.classes.n, "version": result.version,
            "atoms_deleted_or_lost": (atoms[0] - atoms[-1]) if atoms else 0,
            "kinetic_energy_J": [kinetic[0], kinetic[-1]] if kinetic else None}


def _region_from_its_current_place(deck: str, plan, time_s: float) -> str:
    """Define the blade region where it stands at ``time_s`` and move it from there.

    LAMMPS derives a moving region's velocity from the change of its displacement between
    steps, starting from zero displacement, so a region defined with the displacement it has
    at a later time (here: a window started from a snapshot mid-spreading) moves by that whole
    displacement in one step: in the dry reference run's 0.4 s window the kinetic energy grew
    from 1.9e-11 J to 1e-7..3e-6 J and the list was rebuilt every step. Defining the region at
    its current place with a displacement that starts at zero removes the jump.
    """
    shift = plan.blade_front(time_s) - plan.blade_start
    if shift == 0.0:
        return deck
    lines = []
    for line in deck.splitlines():
        if line.startswith("region blade block"):
            words = line.split()
            words[3], words[4] = f"{float(words[3]) + shift:.10g}", f"{float(words[4]) + shift:.10g}"
            line = " ".join(words).replace("move v_blade_shift ", "move v_blade_shift_rel ")
            lines.append(f"variable blade_shift_rel equal v_blade_shift-{shift:.17g}")
        lines.append(line)
    return "\n".join(lines) + "\n"


def _log_particle_steps(layer_dir: Path, bounds_s: list[float]) -> list[float]:
    """Particle-steps of the source run between consecutive ``bounds_s`` (trapezoid over log.csv)."""
    with (layer_dir / "log.csv").open(newline="") as f:
        rows = [(float(r["time_s"]), int(r["step"]), int(r["n_particles"])) for r in csv.DictReader(f)]
    t = np.array([r[0] for r in rows])
    steps = np.array([r[1] for r in rows], dtype=np.float64)
    n = np.array([r[2] for r in rows], dtype=np.float64)
    seg = np.diff(steps) * 0.5 * (n[1:] + n[:-1])
    mid = 0.5 * (t[1:] + t[:-1])
    return [float(seg[(mid >= a) & (mid < b)].sum()) for a, b in zip(bounds_s[:-1], bounds_s[1:])]


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path, help="a layer of a reference-scale run with snapshots")
    ap.add_argument("--at", type=float, nargs="+", default=[0.01, 0.1, 0.4, 0.9, 1.3],
                    help="window start times (s), default 0.01 0.1 0.4 0.9 1.3")
    ap.add_argument("--steps", type=int, default=2000, help="steps per window (default 2000)")
    ap.add_argument("--threads", type=int, default=1, help="cores per engine: numba threads = MPI ranks (default 1)")
    ap.add_argument("--rounds", type=int, default=2, help="turns per engine and window (default 2)")
    ap.add_argument("--no-peer", action="store_true", help="native engine only")
    ap.add_argument("--skin-um", type=float, help="native Verlet skin (um) instead of the run's (a lever)")
    ap.add_argument("--gamma-mJ", type=float,
                    help="run the windows with this surface energy instead of the run's (the states stay the "
                         "run's: e.g. the dry contact law on a cohesive run's spreading configuration)")
    ap.add_argument("--chunks-per-thread", type=int, default=1,
                    help="native work chunks per thread (default 1; more let the tbb threading layer balance)")
    ap.add_argument("--no-profile", action="store_true",
                    help="time every native round as a plain run (no in-loop profile, no kernel shares)")
    ap.add_argument("-o", "--output", type=Path, help="also append the JSON lines to this file")
    args = ap.parse_args(argv)
    layer_dir = args.layer_dir
    if not (layer_dir / "config.toml").exists():
        ap.error(f"{layer_dir} holds no run (no config.toml): give a layer directory of a study or simulate run")
    cfg = load_config(layer_dir / "config.toml")
    if args.skin_um is not None:
        cfg = cfg.with_updates({"numerics.skin_um": args.skin_um})
    source_gamma = cfg.material.surface_energy_mJ_m2
    if args.gamma_mJ is not None:
        cfg = cfg.with_updates({"material.surface_energy_mJ_m2": args.gamma_mJ})
    radii0, _ = generate_powder(cfg, np.random.default_rng(cfg.seed))
    dt = time_step(cfg, radii0)
    snapshots = _snapshots(layer_dir)
    starts = sorted(args.at)
    lines: list[dict] = []

    def emit(record: dict) -> None:
        lines.append(record)
        text = json.dumps(record)
        print(text, flush=True)
        if args.output:
            with args.output.open("a") as f:
                f.write(text + "\n")

    common = {"layer": str(layer_dir), "gamma_mJ_m2": cfg.material.surface_energy_mJ_m2, "dt_s": dt,
              "skin_um": args.skin_um, "run_gamma_mJ_m2": source_gamma,
              "threads": args.threads, "chunks_per_thread": args.chunks_per_thread,
              "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "steps": args.steps,
              "powderbed": powderbed.__version__}
    rates, round_rates = {}, {}
    for t in starts:
        *state, step = window_state(cfg, layer_dir, snapshots, t, dt, args.threads)
        runs = {"native": [], "lammps": [], "lammps_1type": []}
        for r in range(args.rounds):
            runs["native"].append(native_window(cfg, state, dt, step, args.steps, args.threads,
                                                kernels=r == args.rounds - 1 and not args.no_profile,
                                                chunks_per_thread=args.chunks_per_thread))
            if not args.no_peer:
                runs["lammps"].append(lammps_window(cfg, state, dt, step, args.steps, args.threads))
                runs["lammps_1type"].append(lammps_window(cfg, state, dt, step, args.steps, args.threads,
                                                          one_type=True))
        for engine, records in runs.items():
            if not records:
                continue
            best = dict(records[-1])
            best["particle_steps_per_s"] = statistics.median(r["particle_steps_per_s"] for r in records)
            best["rounds_particle_steps_per_s"] = [round(r["particle_steps_per_s"]) for r in records]
            rates[(t, engine)] = best["particle_steps_per_s"]
            round_rates[(t, engine)] = [r["particle_steps_per_s"] for r in records]
            emit({**common, "window_start_s": t, "phase": _phase(cfg, t), **best})
    bounds = [0.0] + [0.5 * (a + b) for a, b in zip(starts[:-1], starts[1:])] + [cfg.phases.end_time_s]
    work = _log_particle_steps(layer_dir, bounds)
    scale = REFERENCE_WIDTH / (cfg.geometry.width_mm * 1e-3)
    summary = {**common, "summary": True, "windows": starts, "window_particle_steps": work,
               "log_complete": bool(abs(max(_log_times(layer_dir)) - cfg.phases.end_time_s) < dt)}
    for engine in ("native", "lammps", "lammps_1type"):
        if (starts[0], engine) not in rates:
            continue
        layer = sum(w / rates[(t, engine)] for t, w in zip(starts, work))
        summary[f"{engine}_layer_wall_s"] = layer
        summary[f"{engine}_reference_layer_wall_h"] = layer * scale / 3600.0
    if not args.no_peer:
        for peer in ("lammps", "lammps_1type"):
            summary[f"ratio_native_over_{peer}"] = {f"{t}": rates[(t, "native")] / rates[(t, peer)] for t in starts}
            paired = {f"{t}": paired_ratios(round_rates[(t, "native")], round_rates[(t, peer)]) for t in starts}
            summary[f"ratio_native_over_{peer}_by_round"] = {t: [round(x, 3) for x in v[0]] for t, v in paired.items()}
            summary[f"ratio_native_over_{peer}_paired_median"] = {t: v[1] for t, v in paired.items()}
    emit(summary)
    return lines


def paired_ratios(native_rounds: list[float], peer_rounds: list[float]) -> tuple[list[float], float]:
    """Round by round native / peer throughput (round k's native turn over the peer's turn k, which followed
    it) and their median."""
    if len(native_rounds) != len(peer_rounds) or not native_rounds:
        raise ValueError(f"paired ratios need as many peer rounds as native ones, at least one (got "
                         f"{len(native_rounds)} and {len(peer_rounds)})")
    ratios = [a / b for a, b in zip(native_rounds, peer_rounds)]
    return ratios, statistics.median(ratios)


def _log_times(layer_dir: Path) -> list[float]:
    with (layer_dir / "log.csv").open(newline="") as f:
        return [float(r["time_s"]) for r in csv.DictReader(f)]


if __name__ == "__main__":
    main()
