"""Where the powder is over time, side by side for several runs: shares of the initial particle count.

    python bench/mass_balance_table.py LAYER_DIR [LAYER_DIR ...] [--at 0.1 0.2 0.3 0.4] [--json]

Each LAYER_DIR is a run directory (``powderbed simulate -o`` or a study's ``layers/<name>``) whose
log.csv has the mass-balance columns (docs/scenario.md). For every time of ``--at`` (the log row
nearest to it) and every category (heap in front of the blade, under the blade, layer behind it,
removed behind x = 0, past x = L, below the substrate), the share of the run's initial particles
there, as a markdown table with one "a / b / c" cell per category (runs in the order given), or
as JSON lines with ``--json``. Runs of different widths compare directly: a share is per particle.
A time past a run's last log row is left out of that run ("-").
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

CATEGORIES = (("heap", "heap_count"), ("under blade", "under_blade_count"), ("layer", "layer_count"),
              ("behind x = 0", "removed_x_min_count"), ("past x = L", "removed_x_max_count"),
              ("below", "removed_z_min_count"))


def shares(log: Path, times: list[float]) -> dict[float, dict[str, float] | None]:
    """Share of the initial particles per category at the log row nearest each time (None past the log)."""
    with log.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "heap_count" not in rows[0]:
        raise SystemExit(f"{log} has no mass-balance columns (a run made before powderbed recorded them)")
    initial = int(rows[0]["n_particles"]) + int(rows[0]["removed"])
    last = float(rows[-1]["time_s"])
    out: dict[float, dict[str, float] | None] = {}
    for t in times:
        if t > last + 1e-9:
            out[t] = None
            continue
        row = min(rows, key=lambda r: abs(float(r["time_s"]) - t))
        out[t] = {name: int(row[column]) / initial for name, column in CATEGORIES}
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--at", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.4, 0.6, 0.9, 1.2, 1.5])
    ap.add_argument("--json", action="store_true", help="JSON lines instead of a markdown table")
    args = ap.parse_args(argv)
    table = {run: shares(run / "log.csv", args.at) for run in args.runs}
    if args.json:
        for run, by_time in table.items():
            for t, values in by_time.items():
                if values is not None:
                    print(json.dumps({"run": str(run), "time_s": t, **values}))
        return
    print("runs: " + "; ".join(f"{k + 1} = {run}" for k, run in enumerate(args.runs)))
    print()
    print("| t (s) | " + " | ".join(name for name, _ in CATEGORIES) + " |")
    print("|---|" + "---|" * len(CATEGORIES))
    for t in args.at:
        if all(table[run][t] is None for run in args.runs):
            continue
        cells = [" / ".join("-" if table[run][t] is None else f"{table[run][t][name]:.3f}" for run in args.runs)
                 for name, _ in CATEGORIES]
        print(f"| {t:g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
