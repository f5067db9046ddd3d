"""Calibration sweep of the angle of repose over sliding friction mu, rolling friction mu_r and surface energy gamma.

Every combination of the config's ``[sweep]`` lists is one repose run in
``OUT/points/mu<mu>_mur<mu_r>_g<gamma>/`` (a :class:`~powderbed.scenarios.rundir.RunDir`): a
finished point is skipped, an unfinished one resumed, so an interrupted sweep continues where it
stopped.  After each point the table ``OUT/repose_sweep.csv`` is rewritten; at the end the
figure ``OUT/repose_sweep.png`` (angle against mu_r, one line per mu, one panel per gamma).
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import os
from pathlib import Path
from typing import Callable

from powderbed.atomic import write_bytes, write_text
from powderbed.config import ConfigError
from powderbed.scenarios.repose import ReposeConfig, describe_angle, load_repose_config, run_repose
from powderbed.scenarios.rundir import CONFIG, RunDir

TABLE = "repose_sweep.csv"
FIGURE = "repose_sweep.png"
SWEEP_CONFIG = "sweep.toml"
POINTS = "points"
COLUMNS = ("friction", "rolling_friction", "surface_energy_mJ_m2", "status", "angle_deg", "angle_uncertainty_deg",
           "angle_left_deg", "angle_left_uncertainty_deg", "angle_right_deg", "angle_right_uncertainty_deg",
           "flank_difference_deg", "steeper_than_deg", "heap_height_mm", "heap_height_over_d50", "at_rest",
           "end_time_s", "n_particles", "removed_count", "wall_time_s", "run_dir")


def grid(cfg: ReposeConfig) -> list[tuple[float, float, float]]:
    """(mu, mu_r, gamma in mJ/m^2) of every point, gamma slowest, mu_r fastest."""
    s = cfg.sweep
    return [(mu, mur, gamma) for gamma, mu, mur in itertools.product(s.surface_energy_mJ_m2, s.friction,
                                                                     s.rolling_friction)]


def point_name(mu: float, mur: float, gamma: float) -> str:
    return f"mu{mu:g}_mur{mur:g}_g{gamma:g}"


def point_config(cfg: ReposeConfig, mu: float, mur: float, gamma: float) -> ReposeConfig:
    return cfg.with_updates({"material.friction": mu, "material.rolling_friction": mur,
                             "material.surface_energy_mJ_m2": gamma}, source="sweep")


def run_sweep(cfg: ReposeConfig, out_dir: str | os.PathLike, force: bool = False,
              progress: Callable[[str], Callable[[dict], None] | None] | None = None,
              echo: Callable[[str], None] | None = None) -> list[dict]:
    """Run every grid point into ``out_dir``; return the table rows (also ``repose_sweep.csv``).

    ``force``: re-run finished and unfinished points; ``progress(name)`` gives the progress
    callback of one point's run (or None); ``echo(line)`` gets one line per finished point.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / SWEEP_CONFIG, cfg.to_toml())
    points = [(p, point_config(cfg, *p)) for p in grid(cfg)]  # all validated before the first run
    rows = []
    for (mu, mur, gamma), point_cfg in points:
        name = point_name(mu, mur, gamma)
        run_dir = out / POINTS / name
        resume = RunDir(run_dir).is_started() and not force
        if resume and load_repose_config(run_dir / CONFIG) != point_cfg:
            raise ConfigError(f"{run_dir} holds a run of another config than this sweep's point {name}; "
                              f"re-run the sweep with --force or choose another output directory")
        summary = run_repose(point_cfg, run_dir, resume=resume, force=force,
                             progress=progress(name) if progress is not None else None)
        rows.append(_row(summary, f"{POINTS}/{name}"))
        write_table(out / TABLE, rows)
        if echo is not None:
            echo(f"{name}: {describe_angle(summary)} ({summary['wall_time_s']:.0f} s wall)")
    plot_sweep(out / FIGURE, rows)
    return rows


def _row(summary: dict, run_dir: str) -> dict:
    p = summary["parameters"]
    row = {"friction": p["friction"], "rolling_friction": p["rolling_friction"],
           "surface_energy_mJ_m2": p["surface_energy_mJ_m2"], "run_dir": run_dir}
    for key in COLUMNS:
        if key not in row:
            row[key] = summary[key]
    return row


def write_table(path: Path, rows: list[dict]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    write_text(path, buffer.getvalue())


def read_table(path: str | os.PathLike) -> list[dict]:
    """Rows of a ``repose_sweep.csv`` with numbers as floats."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for key in COLUMNS:
            if key not in ("run_dir", "at_rest", "status"):
                row[key] = float(row[key])
        row["at_rest"] = row["at_rest"] == "True"
    return rows


def plot_sweep(path: Path, rows: list[dict]) -> Path:
    """Angle against mu_r: one line per mu (error bars: the fit uncertainty), one panel per gamma;
    a heap too steep to fit is an open triangle at its lower bound, no heap a cross at 0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from powderbed.analysis.figures import _save

    gammas = sorted({r["surface_energy_mJ_m2"] for r in rows})
    mus = sorted({r["friction"] for r in rows})
    fig, axes = plt.subplots(1, len(gammas), figsize=(3.6 * len(gammas), 3.2), sharey=True, squeeze=False)
    top = max([r["angle_deg"] + r["angle_uncertainty_deg"] for r in rows if math.isfinite(r["angle_deg"])]
              + [r["steeper_than_deg"] for r in rows if math.isfinite(r["steeper_than_deg"])], default=10.0)
    for ax, gamma in zip(axes[0], gammas):
        for mu in mus:
            sel = sorted((r for r in rows if r["surface_energy_mJ_m2"] == gamma and r["friction"] == mu),
                         key=lambda r: r["rolling_friction"])
            line = ax.errorbar([r["rolling_friction"] for r in sel], [r["angle_deg"] for r in sel],
                               yerr=[r["angle_uncertainty_deg"] for r in sel], marker="o", capsize=3,
                               label=f"mu = {mu:g}")
            steep = [r for r in sel if math.isfinite(r["steeper_than_deg"])]
            if steep:
                ax.plot([r["rolling_friction"] for r in steep], [r["steeper_than_deg"] for r in steep], "^",
                        mfc="none", color=line[0].get_color())
            flat = [r for r in sel if r["status"] == "no heap"]
            if flat:
                ax.plot([r["rolling_friction"] for r in flat], [0.0] * len(flat), "x", color=line[0].get_color())
        ax.set_title(f"gamma = {gamma:g} mJ/m^2", fontsize=9)
        ax.set_xlabel("rolling friction mu_r")
        ax.set_ylim(-3.0, 1.15 * top)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("angle of repose (deg)")
    axes[0][0].legend(fontsize=8)
    fig.text(0.01, -0.08, "error bars: fit standard error; open triangle: column left standing (lower bound); "
             "cross at 0: no heap", fontsize=7)
    return _save(fig, path, write_bytes)
