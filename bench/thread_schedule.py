"""Threading set-ups of the native engine compared on windows of a spreading run, taking turns (issue 12).

    python bench/thread_schedule.py LAYER_DIR --at 0.1 0.4 [--steps 2000] [--threads 2] [--turns 3]
        [--variants omp:1 tbb:4 omp-active:1] [-o results.jsonl]

A variant is ``LAYER:CHUNKS``: the numba threading layer (``omp``: libgomp, the engine's default,
with its 10000 spins before a waiting thread sleeps; ``omp-active``: libgomp with
``OMP_WAIT_POLICY=active``, waiting threads never sleep; ``tbb``: Intel TBB, whose scheduler hands
chunks to whichever thread is free) and the work chunks per thread (``Simulation.chunks_per_thread``).
The threading layer is fixed when numba first loads it, so each turn is a process of its own:
``bench/spreading_throughput.py --no-peer --no-profile --rounds 1`` with the variant's environment.
Turns go variant after variant, ``--turns`` times over, so that the machine's drifts fall on all
variants alike. Windows should start at snapshot times of the run (else every process steps the
run there first, untimed but slow).

Prints one JSON line per window and variant (median, min and max of particle-steps/s over the
turns, and each turn's figure) and one summary line with each variant's median over the median
of the first variant.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
LAYERS = {"omp": {}, "omp-active": {"OMP_WAIT_POLICY": "active"}, "tbb": {}}


def parse_variant(text: str) -> tuple[str, int]:
    """``"tbb:4"`` -> ("tbb", 4); raises ``argparse.ArgumentTypeError`` naming the fix."""
    layer, _, chunks = text.partition(":")
    if layer not in LAYERS or not chunks.isdigit() or not 1 <= int(chunks) <= 64:
        raise argparse.ArgumentTypeError(
            f"variant {text!r}: write LAYER:CHUNKS with LAYER one of {', '.join(LAYERS)} and CHUNKS 1-64, e.g. tbb:4")
    return layer, int(chunks)


def _layer_of(records: list[dict]) -> str | None:
    return next((r.get("threading_layer") for r in records if r.get("threading_layer")), None)


def variant_environment(layer: str) -> dict:
    """The process environment of a variant's turn."""
    env = dict(os.environ)
    for key in ("OMP_WAIT_POLICY", "NUMBA_THREADING_LAYER"):
        env.pop(key, None)
    env["NUMBA_THREADING_LAYER"] = "tbb" if layer == "tbb" else "omp"
    env.update(LAYERS[layer])
    return env


def run_turn(layer_dir: Path, at: list[float], steps: int, threads: int, layer: str, chunks: int) -> list[dict]:
    """One process: the windows on the variant; its per-window JSON lines."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "turn.jsonl"
        cmd = [sys.executable, str(HERE / "spreading_throughput.py"), str(layer_dir), "--at", *map(str, at),
               "--steps", str(steps), "--threads", str(threads), "--rounds", "1", "--no-peer", "--no-profile",
               "--chunks-per-thread", str(chunks), "-o", str(out)]
        done = subprocess.run(cmd, env=variant_environment(layer), capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"turn {layer}:{chunks} failed:\n{done.stderr[-2000:]}")
        records = [r for r in map(json.loads, out.read_text().splitlines()) if not r.get("summary")]
        wanted = "tbb" if layer == "tbb" else "omp"
        if _layer_of(records) != wanted:
            raise SystemExit(f"turn {layer}:{chunks} ran on numba's {_layer_of(records)!r} layer, not {wanted!r}: "
                             f"install the tbb wheel (pip install tbb) or libgomp")
        return records


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path, help="a layer of a run with snapshots")
    ap.add_argument("--at", type=float, nargs="+", required=True, help="window start times (s), snapshot times")
    ap.add_argument("--steps", type=int, default=2000, help="steps per window (default 2000)")
    ap.add_argument("--threads", type=int, default=2, help="numba threads (default 2)")
    ap.add_argument("--turns", type=int, default=3, help="turns per variant (default 3)")
    ap.add_argument("--variants", type=parse_variant, nargs="+",
                    default=[("omp", 1), ("omp-active", 1), ("tbb", 1), ("tbb", 4)],
                    help="LAYER:CHUNKS, the first is the baseline (default omp:1 omp-active:1 tbb:1 tbb:4)")
    ap.add_argument("-o", "--output", type=Path, help="also append the JSON lines to this file")
    args = ap.parse_args(argv)
    if not (args.layer_dir / "config.toml").exists():
        ap.error(f"{args.layer_dir} holds no run (no config.toml): give a layer directory of a study or simulate run")
    if args.turns < 1 or args.steps < 1 or args.threads < 1:
        ap.error("--turns, --steps and --threads must be at least 1")
    rates: dict[tuple[float, str], list[float]] = {}
    for _ in range(args.turns):
        for layer, chunks in args.variants:
            for rec in run_turn(args.layer_dir, args.at, args.steps, args.threads, layer, chunks):
                rates.setdefault((rec["window_start_s"], f"{layer}:{chunks}"), []).append(rec["particle_steps_per_s"])
    lines = []
    names = [f"{layer}:{chunks}" for layer, chunks in args.variants]
    for t in args.at:
        for name in names:
            r = rates[(t, name)]
            lines.append({"layer": str(args.layer_dir), "window_start_s": t, "variant": name,
                          "threads": args.threads, "steps": args.steps, "turns": args.turns,
                          "particle_steps_per_s": statistics.median(r), "min": min(r), "max": max(r),
                          "turns_particle_steps_per_s": [round(x) for x in r]})
    base = names[0]
    lines.append({"summary": True, "baseline": base, "over_baseline": {
        f"{t}": {n: round(statistics.median(rates[(t, n)]) / statistics.median(rates[(t, base)]), 3) for n in names}
        for t in args.at}})
    for rec in lines:
        text = json.dumps(rec)
        print(text, flush=True)
        if args.output:
            with args.output.open("a") as f:
                f.write(text + "\n")
    return lines


if __name__ == "__main__":
    main()
