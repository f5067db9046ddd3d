"""The same spreading scenario on powderbed's engine and on LAMMPS: layer metrics side by side.

Runs a preset (default `quick`) at each --gamma (default 0) and --seed (default the preset's)
with the native engine and with LAMMPS (on each of --ranks), analyses every final layer with the
same AnalysisOptions and prints the packing fraction phi under the mean surface and under the
gap, S_a, S_q, S_sk, S_ku, the std of Q_k and Lambda_mean, plus the wall time of every run (the
LAMMPS scaling); with several seeds, a table of each engine's mean and seed-to-seed std per gamma
(issue 16: agreement within the seed-to-seed scatter).

    python bench/compare_engines.py [--preset quick] [--ranks 1 2] [--gamma 0 0.5] [--seed 1 2]
                                    [-o runs/compare] [--reuse]

The analysis window is the first 70 % of the substrate, as 0-7 mm of the 10 mm reference,
cut into 7 strips. One JSON line per engine run, then the tables.

Two finished studies of the same scenario, one per engine (e.g. the worked example and
bench/studies/medium_lammps_g0.toml), are compared from their layers.csv without running anything:

    python bench/compare_engines.py --studies runs/medium_study runs/medium_lammps_g0 [--markdown]
    python bench/compare_engines.py --studies runs/medium_study,runs/reference_w025_s1,runs/reference_w025_s2 \
        runs/medium_lammps_g0   # the native side pooled over four dry runs

For every gamma both studies have and every statistic of METRICS: each engine's mean and
seed-to-seed sd, and the difference over the pooled seed sd sqrt((sd_native^2 + sd_lammps^2) / 2)
(|z| <= 1: within the seed scatter; a side with a single seed leaves the other side's sd, NaN
when neither has 2 seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
from pathlib import Path

import numpy as np

from powderbed.analysis.layer import AnalysisOptions, analyze_layer
from powderbed.config import load_config
from powderbed.io import read_frame
from powderbed.lammps import run_spreading_lammps
from powderbed.scenarios.spreading import run_spreading

METRICS = ("phi_mean", "phi_gap", "Sa", "Sq", "Ssk", "Sku", "Qk_std", "Lambda_mean")


def analysis_options(cfg) -> AnalysisOptions:
    """Window [0, 0.7 L] in 7 strips (phi_mean and phi_gap are both computed)."""
    window = 0.7 * cfg.geometry.length_mm
    return AnalysisOptions(window_x_mm=(0.0, window), strip_length_mm=window / 7, gap_um=cfg.geometry.gap_um)


def layer_metrics(frame, cfg) -> dict:
    """METRICS of a final layer."""
    metrics = analyze_layer(frame, analysis_options(cfg)).global_metrics
    return {name: metrics[name] for name in METRICS}


def run_case(engine: str, cfg, run_dir: Path, ranks: int, reuse: bool) -> dict:
    """Run (or, with reuse, read back) one engine's spread and analyse its layer."""
    finished = reuse and (run_dir / "summary.json").exists()
    if finished:
        summary = json.loads((run_dir / "summary.json").read_text())
    elif engine == "lammps":
        summary = run_spreading_lammps(cfg, run_dir, ranks=ranks, force=True)
    else:
        summary = run_spreading(cfg, run_dir, force=True)
    metrics = layer_metrics(read_frame(run_dir / "final.h5"), cfg)
    return {
        "engine": engine, "gamma_mJ_m2": cfg.material.surface_energy_mJ_m2, "seed": cfg.seed,
        "ranks_or_threads": summary.get("ranks", summary.get("threads")),
        "n_particles": summary["n_particles"], "removed": summary["removed_count"],
        "wall_s": summary["wall_time_s"], "particle_steps_per_s": summary["particle_steps_per_s"],
        **{name: metrics[name] for name in METRICS}, "run_dir": str(run_dir), "reused": finished,
    }


def _layers_by_gamma(study_dirs: Path | list[Path]) -> dict[float, list[dict]]:
    """The rows of every STUDY_DIR/layers.csv (one engine's studies of the same scenario, e.g. two
    pairs of seeds run at different times), grouped by gamma (mJ/m^2)."""
    groups: dict[float, list[dict]] = {}
    for study_dir in [study_dirs] if isinstance(study_dirs, Path) else study_dirs:
        with (study_dir / "layers.csv").open(newline="") as f:
            rows = list(csv.DictReader(f))
        if not rows:
            raise SystemExit(f"{study_dir / 'layers.csv'} has no layer")
        for row in rows:
            groups.setdefault(float(row["gamma_mJ_m2"]), []).append(row)
    return groups


def _mean_sd(rows: list[dict], name: str) -> tuple[float, float, int]:
    values = [float(row[name]) for row in rows if row.get(name) not in (None, "", "nan")]
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return math.nan, math.nan, 0
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else math.nan, len(values)


def compare_studies(native_dir: Path | list[Path], lammps_dir: Path | list[Path]) -> list[dict]:
    """One record per gamma both sides have and statistic of METRICS: each engine's mean, seed sd and
    number of layers (over all of a side's studies), and the difference over the pooled seed sd (z)."""
    native, lammps = _layers_by_gamma(native_dir), _layers_by_gamma(lammps_dir)
    common = sorted(set(native) & set(lammps))
    if not common:
        raise SystemExit(f"{native_dir} and {lammps_dir} have no gamma in common "
                         f"({sorted(native)} and {sorted(lammps)})")
    records = []
    for gamma in common:
        for name in METRICS:
            n_mean, n_sd, n_seeds = _mean_sd(native[gamma], name)
            l_mean, l_sd, l_seeds = _mean_sd(lammps[gamma], name)
            sds = [sd for sd in (n_sd, l_sd) if math.isfinite(sd)]
            pooled = math.sqrt(statistics.fmean(sd**2 for sd in sds)) if sds else math.nan
            z = (l_mean - n_mean) / pooled if pooled > 0 else (0.0 if l_mean == n_mean else math.nan)
            records.append({"gamma_mJ_m2": gamma, "statistic": name, "native_mean": n_mean, "native_sd": n_sd,
                            "native_seeds": n_seeds, "lammps_mean": l_mean, "lammps_sd": l_sd,
                            "lammps_seeds": l_seeds, "pooled_seed_sd": pooled, "z": z})
    return records


def _studies_main(native_dir: Path, lammps_dir: Path, markdown: bool) -> None:
    records = compare_studies(native_dir, lammps_dir)
    for record in records:
        print(json.dumps(record))
    if markdown:
        print("\n| gamma (mJ/m^2) | statistic | native (mean ± seed sd, seeds) | LAMMPS | z |\n|---|---|---|---|---|")
        for r in records:
            print(f"| {r['gamma_mJ_m2']:g} | {r['statistic']} | {r['native_mean']:.4g} ± {r['native_sd']:.2g} "
                  f"({r['native_seeds']}) | {r['lammps_mean']:.4g} ± {r['lammps_sd']:.2g} ({r['lammps_seeds']}) | "
                  f"{r['z']:+.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--studies", nargs=2, metavar=("NATIVE_STUDY[,...]", "LAMMPS_STUDY[,...]"),
                        help="compare finished studies from their layers.csv instead of running (several "
                             "studies of one engine separated by commas: their layers are pooled)")
    parser.add_argument("--markdown", action="store_true", help="with --studies: also a Markdown table")
    parser.add_argument("--preset", default="quick", help="preset name or scenario TOML (default quick)")
    parser.add_argument("--ranks", type=int, nargs="+", default=[2], help="LAMMPS MPI rank counts to run")
    parser.add_argument("-o", "--output", type=Path, default=Path("runs/compare_engines"), help="parent of the run dirs")
    parser.add_argument("--reuse", action="store_true", help="analyse finished runs in the output instead of rerunning")
    parser.add_argument("--no-native", action="store_true", help="LAMMPS runs only")
    parser.add_argument("--gamma", type=float, nargs="+", default=[0.0], help="surface energies (mJ/m^2)")
    parser.add_argument("--seed", type=int, nargs="+", default=None, help="seeds (default the preset's)")
    args = parser.parse_args()
    if args.studies:
        _studies_main(*([Path(d) for d in side.split(",")] for side in args.studies), args.markdown)
        return
    base = load_config(args.preset)
    rows = []
    for gamma in args.gamma:
        for seed in args.seed or [base.seed]:
            cfg = base.with_updates({"material.surface_energy_mJ_m2": gamma, "seed": seed})
            case = args.output / f"gamma{gamma:g}_seed{seed}"
            if not args.no_native:
                rows.append(run_case("native", cfg, case / "native", 0, args.reuse))
                print(json.dumps(rows[-1]), flush=True)
            for ranks in args.ranks:
                rows.append(run_case("lammps", cfg, case / f"lammps_{ranks}ranks", ranks, args.reuse))
                print(json.dumps(rows[-1]), flush=True)
    print(f"\n{'engine':<8} {'gamma':>5} {'seed':>4} {'cores':>5} {'N':>6} "
          + " ".join(f"{name:>11}" for name in METRICS) + f" {'wall s':>8}")
    for row in rows:
        print(f"{row['engine']:<8} {row['gamma_mJ_m2']:>5g} {row['seed']:>4} {row['ranks_or_threads']:>5} "
              f"{row['n_particles']:>6} " + " ".join(f"{row[name]:>11.4g}" for name in METRICS)
              + f" {row['wall_s']:>8.1f}")
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["engine"], row["ranks_or_threads"], row["gamma_mJ_m2"]), []).append(row)
    if any(len(group) > 1 for group in groups.values()):
        print(f"\nmean +- seed-to-seed std\n{'engine':<8} {'cores':>5} {'gamma':>5} {'seeds':>5} "
              + " ".join(f"{name:>19}" for name in METRICS))
        for (engine, cores, gamma), group in groups.items():
            cells = []
            for name in METRICS:
                values = np.array([row[name] for row in group])
                std = values.std(ddof=1) if len(values) > 1 else float("nan")
                cells.append(f"{values.mean():>10.4g} +- {std:<6.2g}")
            print(f"{engine:<8} {cores:>5} {gamma:>5g} {len(group):>5} " + " ".join(cells))


if __name__ == "__main__":
    main()
