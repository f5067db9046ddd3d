"""How a layer formed: its profiles along x over time, and where the powder went.

For every layer of a study, after the analysis of its final state, :func:`write_profiles`
takes the run's snapshots (``snapshots/snapshot_*.h5``, which a study takes by default, see
:func:`powderbed.study.config.snapshot_interval_s`) and the final configuration and stores, in
``analysis/profiles.npz``, the profile along x of each (:func:`powderbed.analysis.profile.x_profile`:
phi up to the mean surface height and up to the gap, the mean and 95th-percentile surface
height, the covered share) over the whole substrate [0, L].  :func:`read_mass_balance` reads
the mass balance over time from the run's ``log.csv`` (:mod:`powderbed.scenarios.mass_balance`).
Both are read back by the study figures.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from powderbed.analysis.profile import PROFILE_FIELDS, x_profile
from powderbed.atomic import write_bytes
from powderbed.scenarios.mass_balance import CATEGORIES
from powderbed.scenarios.rundir import FINAL, LOG, SNAPSHOTS

PROFILES_FILE = "profiles.npz"
#: bins of a profile along the substrate length L
PROFILE_BINS = 40
UM = 1e-6
MM = 1e-3


def profile_frames(run_dir: Path) -> list[Path]:
    """The snapshots of a run in time order, then its final configuration."""
    return sorted((run_dir / SNAPSHOTS).glob("snapshot_*.h5")) + [run_dir / FINAL]


def write_profiles(run_dir: str | Path, analysis_dir: str | Path, options, length_m: float) -> Path:
    """Profiles along x of every snapshot and of the final state of a run, into analysis_dir/profiles.npz.

    Args:
        run_dir: the layer's run directory (snapshots/, final.h5).
        analysis_dir: where profiles.npz goes.
        options: the layer's :class:`~powderbed.analysis.layer.AnalysisOptions` (grid, gap, substrate,
            window; the window is stored to be marked on the figures).
        length_m: substrate length L (m); the profile spans [0, L] in ``PROFILE_BINS`` bins.

    The file holds ``time_s`` (T,), ``x0_m``, ``x1_m`` (nb,), ``window_x_mm`` (2,) and, per
    field of :data:`~powderbed.analysis.profile.PROFILE_FIELDS`, a (T, nb) array.
    """
    from powderbed.io import read_frame

    run_dir, analysis_dir = Path(run_dir), Path(analysis_dir)
    times, rows = [], []
    for path in profile_frames(run_dir):
        frame = read_frame(path)
        if times and frame.time is not None and frame.time <= times[-1]:
            continue  # the final state repeats the last snapshot
        y_lo, width = float(frame.box.lo[1]), float(frame.box.lengths[1])
        prof = x_profile(frame.positions, frame.radii, (0.0, length_m), (y_lo, y_lo + width),
                         length_m / PROFILE_BINS, options.grid_um * UM, options.gap_um * UM,
                         substrate_z=options.substrate_z_um * UM)
        times.append(float(frame.time) if frame.time is not None else float("nan"))
        rows.append(prof.as_arrays())
    arrays = {"time_s": np.array(times), "window_x_mm": np.array(options.window_x_mm, dtype=np.float64)}
    for name in PROFILE_FIELDS:
        stacked = np.array([row[name] for row in rows])
        arrays[name] = stacked[0] if name in ("x0_m", "x1_m") else stacked
    analysis_dir.mkdir(parents=True, exist_ok=True)
    path = analysis_dir / PROFILES_FILE
    write_bytes(path, lambda fh: np.savez_compressed(fh, **arrays))
    return path


def read_profiles(analysis_dir: str | Path) -> dict[str, np.ndarray] | None:
    """What :func:`write_profiles` stored, or None for a layer analysed before profiles existed."""
    path = Path(analysis_dir) / PROFILES_FILE
    if not path.is_file():
        return None
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def read_mass_balance(run_dir: str | Path) -> dict[str, np.ndarray] | None:
    """The mass balance over time from a run's log.csv: ``time_s``, ``blade_x_mm`` (R,) and, per
    category, ``<category>_count`` and ``<category>_volume_mm3`` (R,); None when the log does not
    record it (a run made before the mass balance, or by an engine that does not log it)."""
    path = Path(run_dir) / LOG
    if not path.is_file():
        return None
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    columns = [f"{c}_{q}" for c in CATEGORIES for q in ("count", "volume_mm3")]
    if not rows or any(not row.get(key) for row in rows for key in columns):
        return None
    out = {key: np.array([float(row[key]) for row in rows]) for key in ("time_s", "blade_x_mm", *columns)}
    return out
