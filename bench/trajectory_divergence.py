"""Do two versions of the engine integrate the same state to the same trajectory?

    python bench/trajectory_divergence.py LAYER_DIR --other OTHER_CHECKOUT [--at 0.5] [--steps 1 10 ...] [--threads 2]

Both versions start from the snapshot of LAYER_DIR (a run with snapshots, e.g.
``runs/medium_study/layers/g0_s1``) nearest at or before ``--at`` (simulated s), build the
scenario's Simulation there on one thread (``--threads``: that many) and step it. After each count in ``--steps`` the
positions and spins are compared particle by particle (by id). This checkout's ``src`` is one
version, OTHER_CHECKOUT's (e.g. ``git worktree add /tmp/old COMMIT``) the other; each runs in
its own process with its own numba cache. ``--other`` may be this checkout itself: the engine
against itself, e.g. on two threads, where a run must still be deterministic.

A refactor that changes only the order of floating-point sums (another pair order, say) gives
differences that start at round-off (1e-20 m) and grow exponentially, as any chaotic granular
flow amplifies them; the two layers then differ as two seeds do, and that is no change of the
physics. A change of the physics (a lost contact history, another force) shows as a jump to
the size of that change at the first step or rebuild it acts on. One JSON line per step count:
max |dx| (m), max |d omega| / max |omega|, the rebuilds of each version and the particles left.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

DEFAULT_STEPS = (1, 3, 10, 30, 100, 300, 1000, 3000, 10000)


def run_worker(layer_dir: Path, at: float, steps: list[int], out: Path, threads: int = 1) -> None:
    """Step the snapshot state with the powderbed on sys.path and save the states by id."""
    from powderbed.config import load_config
    from powderbed.io import read_frame
    from powderbed.scenarios.spreading import simulation_at

    cfg = load_config(layer_dir / "config.toml").with_updates({"numerics.threads": threads})
    snapshots = sorted((layer_dir / "snapshots").glob("snapshot_*.h5"))
    frames = [read_frame(p) for p in snapshots]
    earlier = [f for f in frames if f.time <= at + 1e-9]
    if not earlier:
        raise SystemExit(f"no snapshot of {layer_dir} at or before t = {at} s")
    frame = earlier[-1]
    summary = layer_dir / "summary.json"
    if summary.is_file():
        dt = json.loads(summary.read_text())["dt_s"]
    else:  # a run still going: its time step from its config, as the scenario sets it
        from powderbed.scenarios.spreading import generate_powder, time_step

        dt = time_step(cfg, generate_powder(cfg, np.random.default_rng(cfg.seed))[0])
    sim, _ = simulation_at(cfg, frame.radii, frame.positions, dt, float(frame.time), frame.velocities,
                           frame.angular_velocities)
    result, done = {"time_s": np.array(frame.time)}, 0
    for n in steps:
        sim.step(n - done)
        done = n
        order = np.argsort(sim.ids)
        result[f"ids_{n}"] = sim.ids[order]
        result[f"x_{n}"] = sim.positions[order]
        result[f"w_{n}"] = sim.angular_velocities[order]
        result[f"rebuilds_{n}"] = np.array(sim.rebuild_count)
    np.savez(out, **result)


def _run_version(source_root: Path, layer_dir: Path, at: float, steps: list[int], out: Path, threads: int) -> None:
    env = dict(os.environ, PYTHONPATH=str(source_root / "src"),
               NUMBA_CACHE_DIR=str(source_root / ".numba_cache"))
    cmd = [sys.executable, __file__, str(layer_dir), "--at", str(at), "--worker", str(out), "--threads", str(threads),
           "--steps", *map(str, steps)]
    subprocess.run(cmd, env=env, check=True)


def compare(a: dict, b: dict, steps: list[int]) -> list[dict]:
    """One record per step count: the largest position and spin differences over common ids."""
    records = []
    for n in steps:
        ids_a, ids_b = a[f"ids_{n}"], b[f"ids_{n}"]
        common = np.intersect1d(ids_a, ids_b)
        in_a, in_b = np.isin(ids_a, common), np.isin(ids_b, common)
        dx = float(np.abs(a[f"x_{n}"][in_a] - b[f"x_{n}"][in_b]).max())
        spin = np.abs(a[f"w_{n}"][in_a]).max()
        dw = float(np.abs(a[f"w_{n}"][in_a] - b[f"w_{n}"][in_b]).max() / spin) if spin > 0 else 0.0
        records.append({"steps": n, "max_dx_m": dx, "max_dw_rel": dw,
                        "rebuilds": [int(a[f"rebuilds_{n}"]), int(b[f"rebuilds_{n}"])],
                        "particles": [int(ids_a.size), int(ids_b.size)]})
    return records


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("layer_dir", type=Path, help="a layer of a run with snapshots")
    ap.add_argument("--other", type=Path, help="the other version's checkout (its src/ is imported)")
    ap.add_argument("--at", type=float, default=0.5, help="start from the snapshot at or before this time (s)")
    ap.add_argument("--steps", type=int, nargs="+", default=list(DEFAULT_STEPS),
                    help="step counts after which the states are compared (increasing)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads of each version (default 1)")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.threads < 1:
        ap.error(f"--threads {args.threads} must be at least 1")
    steps = sorted(set(args.steps))
    if args.worker is not None:
        run_worker(args.layer_dir.resolve(), args.at, steps, args.worker, args.threads)
        return []
    if args.other is None or not (args.other / "src" / "powderbed").is_dir():
        ap.error("--other must be a powderbed checkout (with src/powderbed), e.g. from `git worktree add`")
    here = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        outs = [Path(tmp) / "this.npz", Path(tmp) / "other.npz"]
        for root, out in zip((here, args.other.resolve()), outs):
            _run_version(root, args.layer_dir.resolve(), args.at, steps, out, args.threads)
        a, b = (dict(np.load(p)) for p in outs)
    records = compare(a, b, steps)
    for r in records:
        r.update(layer=str(args.layer_dir), start_time_s=float(a["time_s"]), other=str(args.other), threads=args.threads)
        print(json.dumps(r))
    return records


if __name__ == "__main__":
    main()
