"""One kernel of two versions of the engine, timed in turns in one process on a run's state.

    python bench/kernel_ab.py LAYER_DIR --other OTHER_CHECKOUT --kernel pair|build [--at 0.01]
        [--threads 1 2] [--rounds 9] [--calls 40] [-o out.jsonl]

On this 2-vCPU VM the machine's speed swings by 1.5x between runs of a minute or two (the same
kernel, the same state: 1-thread pair kernel 71 and 107 ns per particle in two runs of
``engine_kernels.py`` on 2026-12-24), so two versions timed in separate processes, even in
turns, differ by more than most changes do. Here both run in the same process, call after
call: the other checkout's file of the kernel (``engine/forces.py`` for ``pair``,
``engine/neighbours.py`` for ``build``) is loaded as a module of its own, beside this
checkout's; everything else (the state, the other engine modules the file imports) is this
checkout's. So it compares a change within that one file, e.g. a worktree of the commit before
(``git worktree add /tmp/base HEAD``) against the working tree.

The state is the run's at ``--at`` s (as ``spreading_throughput.py`` sets up its windows, then
200 steps). Both versions must give the same bits on it; the tool stops if they do not:

- ``pair``: ``forces.pair_forces`` once from the same contact history (springs, flags and
  the force buffers compared);
- ``build``: ``neighbours.build_half_list`` on the list's reference positions (the list
  compared).

Each round times ``--calls`` calls of each version, this one and the other in turns, the state
restored before each; per thread count one JSON line: ns per listed pair (``pair``, the
buffers cleared after each call as ``finish_step`` would) or ms per build (``build``), medians
and minima over the rounds for both versions, and other / this.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from engine_kernels import _run_state  # noqa: E402

import powderbed.engine as engine_package  # noqa: E402
from powderbed.engine import forces, neighbours  # noqa: E402

#: the engine file each kernel lives in, and its module in this checkout
KERNEL_FILES = {"pair": ("forces.py", forces), "build": ("neighbours.py", neighbours)}


def load_other(checkout: Path, kernel: str):
    """The other checkout's module of ``kernel``, loaded under a name of its own.

    Its kernels are cached in a directory of their own, named (as the module) by a digest of the file and
    of this checkout's engine cache (``powderbed.engine._engine_cache_dir``, a digest of this engine's
    sources, whose functions the file's kernels inline): numba's cache records the module of each compiled
    function and imports it again when it loads one, and does not notice a change of an inlined function in
    another file, so a cache shared with the file loaded under another name, or beside another engine,
    would fail to load or be stale. The module is registered in ``sys.modules`` for that import.
    """
    file_name, _ = KERNEL_FILES[kernel]
    path = Path(checkout).resolve() / "src" / "powderbed" / "engine" / file_name
    if not path.is_file():
        raise SystemExit(f"--other {checkout}: no {path.relative_to(Path(checkout).resolve())} there; give a "
                         f"checkout of powderbed (e.g. git worktree add /tmp/base HEAD)")
    engine_cache = engine_package._engine_cache_dir()
    digest = hashlib.sha1(path.read_bytes() + engine_cache.encode()).hexdigest()[:16]
    name = f"kernel_ab_other_{kernel}_{digest}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    previous = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = os.path.join(os.path.dirname(engine_cache), f"kernel_ab-{digest}")
    try:
        spec.loader.exec_module(module)
    finally:
        numba.config.CACHE_DIR = previous
    return module


def _pair_case(sim, module):
    """(call, bits) for ``module.pair_forces`` on the state of ``sim``: one call (the buffers cleared after it),
    and one call returning the springs, flags and buffers it left."""
    lst, p = sim._list, sim._p
    scratch = np.zeros((lst.scratch.shape[0], module.SCRATCH_FIELDS, lst.scratch.shape[2]))
    gathered = np.zeros((lst.gathered.shape[0], module.GATHER_FIELDS, lst.gathered.shape[2]))
    args = (p.kinematics, lst.row_start, lst.neighbours, lst.owner, lst.spring, lst.flags, lst.radius_jkr,
            lst.bounds, lst.buf, scratch, gathered, sim._prm, sim._cohesive, lst.reach, sim.dt, sim._box.periodic,
            sim._box.lengths, sim.max_overlap_fraction, np.zeros(lst.bounds.size - 1))

    def call():
        module.pair_forces(*args)
        lst.buf[...] = 0.0

    def bits():
        module.pair_forces(*args)
        return [lst.spring.copy(), lst.flags.copy(), lst.buf.copy()]

    return call, bits


def _build_args(sim):
    """``build_half_list``'s arguments for the list of ``sim``'s current state (its reference positions)."""
    p = sim._p
    reach = sim._reach_extra()
    origin, length, count = sim._cell_grid(p.reference, sim._cell_min(p.radii, reach))
    keys = neighbours.cell_keys(p.reference, origin, length, count)
    start = neighbours.cell_starts(keys, int(count.prod()))
    return (p.reference, p.radii, start, origin, length, count, sim._box.periodic, sim._box.lengths,
            reach + sim._skin)


def compare(sim, other, kernel: str, threads: list[int], rounds: int, calls: int) -> list[dict]:
    """Time ``kernel`` of this checkout and of module ``other`` in turns on the state of ``sim``."""
    sim.step(0)
    sim._ensure_list()
    this = KERNEL_FILES[kernel][1]
    lst = sim._list
    if kernel == "pair":
        state = [lst.spring, lst.flags, lst.buf]
        saved = [a.copy() for a in state]

        def restore():
            for a, s in zip(state, saved):
                a[...] = s

        cases = {"this": _pair_case(sim, this), "other": _pair_case(sim, other)}
        results = {}
        for name, (_, bits) in cases.items():
            restore()
            results[name] = bits()
        restore()
        same = all(np.array_equal(a, b) for a, b in zip(results["this"], results["other"]))
        unit, scale = "ns_per_listed_pair", 1e9 / max(lst.neighbours.size, 1)
    else:
        args = _build_args(sim)

        def restore():
            pass

        cases = {"this": (lambda: this.build_half_list(*args), None),
                 "other": (lambda: other.build_half_list(*args), None)}
        a, b = this.build_half_list(*args), other.build_half_list(*args)
        same = np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        unit, scale = "ms_per_build", 1e3
    if not same:
        raise SystemExit(f"the two versions of the {kernel} kernel give different results on this state: "
                         "kernel_ab times bit-identical changes only")
    lines = []
    for t in threads:
        numba.set_num_threads(t)
        for call, _ in cases.values():  # warm up at this thread count
            restore()
            call()
        times = {"this": [], "other": []}
        for _ in range(rounds):
            for name, (call, _) in cases.items():
                restore()
                start = time.perf_counter()
                for _ in range(calls):
                    call()
                times[name].append((time.perf_counter() - start) / calls * scale)
        restore()
        med = {k: statistics.median(v) for k, v in times.items()}
        lines.append({"kernel": kernel, "threads": t, "unit": unit, "n": int(len(sim._p)),
                      "listed_pairs": int(lst.neighbours.size), "same_bits": True,
                      "this_median": round(med["this"], 4), "other_median": round(med["other"], 4),
                      "this_min": round(min(times["this"]), 4), "other_min": round(min(times["other"]), 4),
                      "other_over_this": round(med["other"] / med["this"], 4), "rounds": rounds, "calls": calls})
    return lines


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("layer", type=Path, help="a layer directory of a run with snapshots")
    ap.add_argument("--other", type=Path, required=True, help="the other checkout (its src/ holds the engine)")
    ap.add_argument("--kernel", choices=sorted(KERNEL_FILES), required=True)
    ap.add_argument("--at", type=float, default=0.01, help="simulated time of the state (s)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--calls", type=int, default=40)
    ap.add_argument("-o", "--output", type=Path, help="append the JSON lines to this file too")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.calls < 1 or min(args.threads) < 1:
        ap.error("--rounds, --calls and --threads must be positive")
    other = load_other(args.other, args.kernel)
    sim = _run_state(args.layer, args.at, max(args.threads))
    lines = compare(sim, other, args.kernel, args.threads, args.rounds, args.calls)
    for line in lines:
        line.update({"layer": str(args.layer), "at_s": args.at, "other": str(args.other)})
        print(json.dumps(line), flush=True)
        if args.output:
            with open(args.output, "a") as f:
                f.write(json.dumps(line) + "\n")
    return lines


if __name__ == "__main__":
    main()
