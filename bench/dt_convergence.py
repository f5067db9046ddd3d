"""What the default time step buys: results at dt = default, /2, /4, paired seeds (issue 17).

    python bench/dt_convergence.py bed   [--n 300] [--seeds 8] [--gamma-mJ 0.5] [--settle-ms 50]
    python bench/dt_convergence.py quick [--seeds 3] [--gamma-mJ 0 0.5] [-o DIR]
    python bench/dt_convergence.py figure RESULTS.jsonl [-o dt_convergence.png]

``bed``: N default-PSD spheres poured into a periodic box (0.4 mm square for 300) onto a
cohesive floor, settled for ``--settle-ms``; measures the coordination number (particle
contacts per particle) and the mean centre height. The same seed gives the same initial
bed at every dt (paired comparison). dt = default is what the engine picks, 0.2 t_R of the
PSD's smallest diameter (12 um), not of the smallest generated particle, so that every seed
runs at the same dt.

``quick``: the quick preset's spreading run and layer analysis at each dt (phi for both
h_ref, S_a, removed count), per seed and gamma. Here dt = default is the scenario's own, 0.2
t_R of the smallest particle of the seed's powder (about 1.2 x the PSD's 2.94e-7 s for the
quick preset's ~930 particles): the time step a quick run really takes.

Each case prints one JSON line; ``figure`` plots a file of them (one panel per measure,
value relative to the dt/4 value of the same seed, mean and spread over seeds).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from settled_bed import SIDE_20K, default_psd  # noqa: E402

from powderbed import Material  # noqa: E402
from powderbed.engine import PlaneWall, Simulation  # noqa: E402
from powderbed.scenarios.generation import place_without_overlap  # noqa: E402

FACTORS = (1, 2, 4)
D_MIN = 12e-6  # m, smallest diameter of the default PSD


def bed_case(n: int, seed: int, factor: int, gamma: float, settle_s: float) -> dict:
    rng = np.random.default_rng(seed)
    radii = default_psd().sample(n, rng) / 2
    side = SIDE_20K * math.sqrt(n / 20000)
    height = 4.0 / 3.0 * np.pi * np.sum(radii**3) / (0.3 * side * side)
    lo, hi = np.zeros(3), np.array([side, side, height])
    positions = place_without_overlap(radii, lo, hi, rng)
    material = Material(surface_energy=gamma)
    dt0 = material.default_time_step(D_MIN / 2)
    sim = Simulation(material, box_lo=lo, box_hi=hi, periodic=(True, True, False), dt=dt0 / factor, threads=1)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_particles(positions, radii)
    start = time.perf_counter()
    sim.run(settle_s)
    return {"case": "bed", "n": n, "seed": seed, "gamma_J_m2": gamma, "dt_factor": factor, "dt_s": sim.dt,
            "settle_s": settle_s, "coordination": sim.contacts_per_particle(),
            "mean_height_m": float(sim.positions[:, 2].mean()), "kinetic_energy_J": sim.kinetic_energy(),
            "wall_s": time.perf_counter() - start}


def quick_case(seed: int, factor: int, gamma_mJ: float, out: Path) -> dict:
    from powderbed.analysis.layer import AnalysisOptions, analyze_layer
    from powderbed.config import preset
    from powderbed.io import read_frame
    from powderbed.scenarios.spreading import generate_powder, run_spreading, time_step
    from powderbed.analysis.defaults import scenario_defaults

    cfg = preset("quick").with_updates({"seed": seed, "material.surface_energy_mJ_m2": gamma_mJ})
    # the default a user gets: 0.2 t_R of the smallest particle of this seed's powder
    dt0 = time_step(cfg, generate_powder(cfg, np.random.default_rng(cfg.seed))[0])
    cfg = cfg.with_updates({"numerics.dt_s": dt0 / factor})
    run_dir = out / f"quick_g{gamma_mJ:g}_s{seed}_f{factor}"
    start = time.perf_counter()
    summary = run_spreading(cfg, run_dir, resume=run_dir.exists(), force=False)
    wall = time.perf_counter() - start
    res = analyze_layer(read_frame(run_dir / "final.h5"), AnalysisOptions(**scenario_defaults(cfg)))
    g = res.global_metrics
    row = {"case": "quick", "seed": seed, "gamma_mJ_m2": gamma_mJ, "dt_factor": factor, "dt_s": dt0 / factor,
           "removed": summary.get("removed_count"), "wall_s": wall}
    for key in ("phi", "phi_mean", "phi_gap", "Sa", "Sq", "exposed_fraction", "Qk_std", "Lambda_mean",
                "n_particles"):
        if key in g:
            row[key] = g[key]
    return row


def figure(path: Path, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in path.read_text().splitlines() if line.startswith("{")]
    skip = {"case", "n", "seed", "gamma_J_m2", "gamma_mJ_m2", "dt_factor", "dt_s", "settle_s", "wall_s",
            "kinetic_energy_J"}
    groups: dict[tuple, dict] = {}
    for r in rows:
        gamma = r.get("gamma_J_m2", r.get("gamma_mJ_m2"))
        groups.setdefault((r["case"], gamma), {}).setdefault(r["seed"], {})[r["dt_factor"]] = r
    keys = sorted({k for r in rows for k, v in r.items()
                   if k not in skip and isinstance(v, (int, float)) and not isinstance(v, bool)})
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.0), squeeze=False)
    for ax, key in zip(axes[0], keys):
        for (case, gamma), seeds in sorted(groups.items(), key=str):
            rel = {f: [] for f in FACTORS}
            for by_factor in seeds.values():
                ref = by_factor.get(4, {}).get(key)
                for f in FACTORS:
                    v = by_factor.get(f, {}).get(key)
                    if ref not in (None, 0) and v is not None:
                        rel[f].append(v / ref - 1.0)
            fs = [f for f in FACTORS if rel[f]]
            if not fs:
                continue
            mean = [100 * np.mean(rel[f]) for f in fs]
            err = [100 * np.std(rel[f], ddof=1) / math.sqrt(len(rel[f])) if len(rel[f]) > 1 else 0 for f in fs]
            ax.errorbar([1 / f for f in fs], mean, yerr=err, marker="o", capsize=3, label=f"{case}, gamma {gamma:g}")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xscale("log", base=2)
        ax.set_xlabel("dt / default")
        ax.set_ylabel(f"{key}: change vs dt/4 (%)")
        ax.set_title(key, fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    print(f"figure written: {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    bed = sub.add_parser("bed")
    bed.add_argument("--n", type=int, default=300)
    bed.add_argument("--seeds", type=int, default=8)
    bed.add_argument("--gamma-mJ", type=float, default=0.5)
    bed.add_argument("--settle-ms", type=float, default=50.0)
    bed.add_argument("--factors", type=int, nargs="+", default=list(FACTORS))
    bed.add_argument("--uncapped", action="store_true",
                     help="no dashpot cap (the engine before issue 17), for a before/after comparison")
    quick = sub.add_parser("quick")
    quick.add_argument("--seeds", type=int, default=3)
    quick.add_argument("--gamma-mJ", type=float, nargs="+", default=[0.0, 0.5])
    quick.add_argument("-o", type=Path, default=None, help="run directories (default: a temporary folder)")
    fig = sub.add_parser("figure")
    fig.add_argument("results", type=Path)
    fig.add_argument("-o", type=Path, default=Path("dt_convergence.png"))
    args = parser.parse_args()
    if args.what == "figure":
        figure(args.results, args.o)
        return
    if args.what == "bed":
        if args.uncapped:
            import powderbed.engine.laws as laws
            laws.NORMAL_DAMPING_RATE_LIMIT = laws.TANGENTIAL_DAMPING_RATE_LIMIT = math.inf
        for seed in range(1, args.seeds + 1):
            for f in args.factors:
                row = bed_case(args.n, seed, f, args.gamma_mJ * 1e-3, args.settle_ms * 1e-3)
                row["damping_cap"] = not args.uncapped
                print(json.dumps(row), flush=True)
        return
    out = args.o or Path(tempfile.mkdtemp(prefix="dt_convergence_"))
    for gamma in args.gamma_mJ:
        for seed in range(1, args.seeds + 1):
            for f in FACTORS:
                print(json.dumps(quick_case(seed, f, gamma, out)), flush=True)


if __name__ == "__main__":
    main()
