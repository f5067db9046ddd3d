"""Where a finished (or running) spreading run spent its wall time, phase by phase, from its own log.

    python bench/run_phases.py LAYER_DIR [--against OTHER_LAYER_DIR] [--bin 0.1] [--markdown] [-o out.jsonl]
                               [--figure throughput.png]

The windows of ``bench/spreading_throughput.py`` time short stretches of a run from its snapshots;
this reads what the whole run itself did. LAYER_DIR is a run directory (``powderbed simulate -o``
or a study's ``layers/<name>``) with a ``log.csv``: one row per log interval with the cumulative
``wall_s`` (continued across resumes from a checkpoint), the step and the particle count. The run
is cut into segments: its phases (deposition, spreading, relaxation; the log's ``phase`` column),
each cut again every ``--bin`` s of simulated time if given. Per segment one JSON line: the
simulated time span, steps, particle-steps (trapezoid over the log rows, as ``summary.json``
counts them), wall seconds, particle-steps per second and the mean particle count; a last line
gives the whole run (and its ``summary.json`` wall time where one exists).

``--against`` reads a second run of the same scenario (e.g. the same layer on an older engine) and
adds its wall seconds and the ratio other / this per segment: a run's rate is what the segment's
work cost on the machine as it then was, so compare runs made in comparable conditions, and read
the log's wall time across a resume: the rows are continuous, and a pause shows as a jump.
``--figure`` draws particle-steps per second against simulated time for the run(s).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jsonl import emit  # noqa: E402

REQUIRED = ("step", "time_s", "phase", "n_particles", "wall_s")


def read_log(layer_dir: Path) -> dict[str, np.ndarray]:
    """A run's log.csv as arrays (time_s, step, n_particles, wall_s, phase); clear errors for a bad log."""
    path = Path(layer_dir) / "log.csv"
    if not path.is_file():
        raise SystemExit(f"{path}: no log.csv (give a run directory: `powderbed simulate -o DIR` or a study's layers/NAME)")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in REQUIRED if c not in (reader.fieldnames or [])]
        if missing:
            raise SystemExit(f"{path}: the columns {', '.join(missing)} are missing (not a spreading run's log)")
        rows = list(reader)
    if len(rows) < 2:
        raise SystemExit(f"{path}: {len(rows)} log row(s); at least two are needed to time anything")
    log = {"time_s": np.array([float(r["time_s"]) for r in rows]),
           "step": np.array([int(r["step"]) for r in rows], dtype=np.int64),
           "n_particles": np.array([int(r["n_particles"]) for r in rows], dtype=np.float64),
           "wall_s": np.array([float(r["wall_s"]) for r in rows]),
           "phase": np.array([r["phase"] for r in rows])}
    if np.any(np.diff(log["step"]) <= 0):
        raise SystemExit(f"{path}: the steps do not increase from row to row (a log written by two runs at once?)")
    return log


def segments(log: dict[str, np.ndarray], bin_s: float | None) -> list[tuple[str, float, float]]:
    """(phase, t_start, t_end) of each segment: the phases in the log's order, each cut every ``bin_s``.

    The interval between two log rows belongs to the phase of its later row (the phase the run was
    in while it stepped there) and to the bin of its midpoint; a segment is a run of consecutive
    intervals with the same phase and bin, from its first row's time to its last row's."""
    t, phase = log["time_s"], log["phase"][1:]
    mid = 0.5 * (t[1:] + t[:-1])
    bins = np.floor(mid / bin_s).astype(np.int64) if bin_s else np.zeros(mid.size, dtype=np.int64)
    out = []
    first = 0
    for k in range(1, mid.size + 1):
        if k == mid.size or phase[k] != phase[first] or bins[k] != bins[first]:
            out.append((str(phase[first]), float(t[first]), float(t[k])))
            first = k
    return out


def measure(log: dict[str, np.ndarray], t0: float, t1: float) -> dict:
    """Steps, particle-steps and wall seconds of the log intervals whose midpoint lies in [t0, t1)."""
    t, steps, n, wall = log["time_s"], log["step"].astype(np.float64), log["n_particles"], log["wall_s"]
    mid = 0.5 * (t[1:] + t[:-1])
    pick = (mid >= t0) & (mid < t1)
    d_steps = np.diff(steps)[pick]
    p_steps = (np.diff(steps) * 0.5 * (n[1:] + n[:-1]))[pick]
    d_wall = np.diff(wall)[pick]
    total_steps, total_p, total_wall = float(d_steps.sum()), float(p_steps.sum()), float(d_wall.sum())
    return {"steps": int(total_steps), "particle_steps": total_p, "wall_s": total_wall,
            "particle_steps_per_s": total_p / total_wall if total_wall > 0 else math.nan,
            "mean_particles": total_p / total_steps if total_steps else math.nan}


def profile(layer_dir: Path, bin_s: float | None = None, against: Path | None = None) -> list[dict]:
    """One record per segment of the run in ``layer_dir`` and a last one for the whole run."""
    log = read_log(layer_dir)
    other = read_log(against) if against else None
    records = []
    for name, t0, t1 in segments(log, bin_s):
        rec = {"run": str(layer_dir), "phase": name, "t_start_s": round(t0, 6), "t_end_s": round(t1, 6),
               **measure(log, t0, t1)}
        if other is not None:
            theirs = measure(other, t0, t1)
            rec["against"] = str(against)
            rec["against_wall_s"] = theirs["wall_s"]
            rec["against_particle_steps_per_s"] = theirs["particle_steps_per_s"]
            rec["wall_ratio_against_over_this"] = theirs["wall_s"] / rec["wall_s"] if rec["wall_s"] > 0 else math.nan
        records.append(rec)
    whole = {"run": str(layer_dir), "phase": "whole run", "t_start_s": float(log["time_s"][0]),
             "t_end_s": float(log["time_s"][-1]), **measure(log, -math.inf, math.inf)}
    summary = Path(layer_dir) / "summary.json"
    if summary.is_file():
        whole["summary_wall_time_s"] = json.loads(summary.read_text()).get("wall_time_s")
    if other is not None:
        # over this run's span only (a run still going compares with the same part of the other)
        theirs = measure(other, whole["t_start_s"], whole["t_end_s"])
        whole["against"] = str(against)
        whole["against_wall_s"] = theirs["wall_s"]
        whole["wall_ratio_against_over_this"] = theirs["wall_s"] / whole["wall_s"] if whole["wall_s"] > 0 else math.nan
    records.append(whole)
    return records


def markdown(records: list[dict]) -> str:
    against = "against" in records[0]
    head = "| phase | t (s) | mean particles | particle-steps | wall (s) | particle-steps/s |"
    rule = "|---|---|---|---|---|---|"
    if against:
        head += " other run's wall (s) | other / this |"
        rule += "---|---|"
    lines = [head, rule]
    for r in records:
        cells = [r["phase"], f"{r['t_start_s']:.3g}-{r['t_end_s']:.3g}", f"{r['mean_particles']:.0f}",
                 f"{r['particle_steps']:.3g}", f"{r['wall_s']:.0f}", f"{r['particle_steps_per_s']:.3g}"]
        if against:
            cells += [f"{r['against_wall_s']:.0f}", f"{r['wall_ratio_against_over_this']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(runs: list[Path], path: Path) -> None:
    """Particle-steps per second of each log interval against simulated time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for run in runs:
        log = read_log(run)
        rate = np.diff(log["step"]) * 0.5 * (log["n_particles"][1:] + log["n_particles"][:-1]) / np.diff(log["wall_s"])
        ax.step(log["time_s"][1:], rate, where="pre", label=str(run))
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("particle-steps per second")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path, help="a run directory with log.csv")
    ap.add_argument("--against", type=Path, help="a second run of the same scenario to compare with")
    ap.add_argument("--bin", type=float, help="also cut each phase every BIN s of simulated time")
    ap.add_argument("--markdown", action="store_true", help="a markdown table instead of JSON lines")
    ap.add_argument("-o", "--output", type=Path, help="append the JSON lines to this file")
    ap.add_argument("--figure", type=Path, help="write particle-steps/s against simulated time (PNG)")
    args = ap.parse_args(argv)
    if args.bin is not None and not args.bin > 0:
        ap.error(f"--bin {args.bin} must be a positive time in s (e.g. --bin 0.1)")
    records = profile(args.layer_dir, args.bin, args.against)
    if args.markdown:
        print(markdown(records))
        if args.output:  # the JSON lines to the file only: stdout holds the table
            with args.output.open("a") as fh:
                fh.writelines(json.dumps(r) + "\n" for r in records)
    else:
        for r in records:
            emit(r, args.output)
    if args.figure:
        figure([args.layer_dir] + ([args.against] if args.against else []), args.figure)
    return records


if __name__ == "__main__":
    main()
