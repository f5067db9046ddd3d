"""Pair-kernel cost against the age of the state: does the kernel get dearer as a window runs? (issue 12)

    python bench/kernel_state_age.py LAYER_DIR AT STEPS[,STEPS...] [-o results.jsonl]

From the run's snapshot at AT s (spreading_throughput's window set-up, 1 thread), step on to each
STEPS after the snapshot and time the pair kernel alone there (engine_kernels.time_kernels, 20 calls x
3 rounds, median). One JSON line per point: ns per listed pair, the share of listed pairs with the
touch flag, the mean tangential spring length (m) and the list rebuilds so far.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import spreading_throughput as st  # noqa: E402
from engine_kernels import time_kernels  # noqa: E402

from powderbed.config import load_config  # noqa: E402
from powderbed.engine.laws import FLAG_TOUCH  # noqa: E402
from powderbed.scenarios.spreading import generate_powder, time_step  # noqa: E402


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path, help="a layer of a spreading run with snapshots")
    ap.add_argument("at", type=float, help="simulated time of the snapshot to start from (s)")
    ap.add_argument("steps", help="comma-separated step counts after the snapshot, increasing")
    ap.add_argument("-o", "--output", type=Path, help="also append the JSON lines to this file")
    args = ap.parse_args(argv)
    targets = [int(x) for x in args.steps.split(",")]
    if any(b < a for a, b in zip(targets, targets[1:])) or targets[0] < 0:
        ap.error(f"steps = {args.steps!r} must be non-negative and increasing, e.g. 0,200,1000")
    cfg = load_config(args.layer_dir / "config.toml")
    dt = time_step(cfg, generate_powder(cfg, np.random.default_rng(cfg.seed))[0])
    *state, step = st.window_state(cfg, args.layer_dir, st._snapshots(args.layer_dir), args.at, dt, 1)
    sim = st.build_native(cfg, state, dt, step * dt, 1)
    lines, done = [], 0
    for target in targets:
        sim.step(target - done)
        done = target
        t = time_kernels(sim, 1, repeats=20, rounds=3)
        lst = sim._list  # a profile, not an API use
        spring = lst.spring[:3]
        record = {"steps_after_snapshot": target, "n": t["n"], "listed": t["listed_pairs"],
                  "pair_ns_per_listed_pair": round(statistics.median(t["pair_s"]) / t["listed_pairs"] * 1e9, 2),
                  "touch_flag_share": round(float((lst.flags & FLAG_TOUCH).mean()), 3),
                  "mean_spring_m": float(np.sqrt((spring * spring).sum(axis=0)).mean()),
                  "rebuilds": sim.rebuild_count}
        lines.append(record)
        print(json.dumps(record), flush=True)
        if args.output:
            with args.output.open("a") as f:
                f.write(json.dumps(record) + "\n")
    return lines


if __name__ == "__main__":
    main()
