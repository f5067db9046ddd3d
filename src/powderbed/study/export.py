"""A study's results without its particle files: what a worked example commits and re-renders.

:func:`export_results` copies what ``powderbed report`` reads (study.json; per layer its record,
config, summary, log.csv and the analysis tables and arrays) from a finished study into another
folder and renders the report there. Particle files (final.h5, .vtu, snapshots, checkpoints) and
the per-layer analysis figures stay behind; the height map, a few MB per layer at the default
1 um grid, is block-averaged to at most ``max_map_points`` grid points for the height-map figure
(the metrics were computed on the full map and are copied as they are).
"""

from __future__ import annotations

import math
import shutil
import warnings
from pathlib import Path

import numpy as np

from powderbed.atomic import atomic_path, write_bytes
from powderbed.study.layout import ANALYSIS_DIR, LAYER_RECORD, LAYERS_DIR, STUDY_RECORD

#: files of a layer's run directory the report reads (those missing in a run are skipped)
LAYER_FILES = (LAYER_RECORD, "config.toml", "summary.json", "log.csv")
#: files of a layer's analysis/ folder the report reads, besides the height map
ANALYSIS_FILES = ("metrics.json", "metrics.csv", "strips.csv", "distributions.npz", "profiles.npz")
HEIGHT_MAP = "height_map.npz"
#: grid points a copied height map keeps at most (about 0.6 MB per layer)
MAX_MAP_POINTS = 150_000


class ExportError(ValueError):
    """The study cannot be exported (not a study, a layer unfinished, the target is the study itself)."""


def reduced_height_map(source: Path, target: Path, max_points: int = MAX_MAP_POINTS) -> int:
    """Write the height map ``source`` block-averaged (NaN-aware) by the smallest integer factor that
    leaves at most ``max_points`` grid points; returns the factor (1: copied unchanged).

    Trailing grid points that do not fill a block are dropped (less than factor x dx at the
    window's end and across the width); ``reduced_by`` in the file records the factor relative to
    the analysis grid, so a map already reduced (an exported folder exported again) records both."""
    with np.load(source) as data:
        z = data["z_m"]
        fields = {key: data[key] for key in data.files if key not in ("z_m", "reduced_by")}
        earlier = int(data["reduced_by"]) if "reduced_by" in data.files else 1
    factor = max(1, math.floor(math.sqrt(z.size / max_points)))  # the trimmed blocks may allow less than ceil
    while (z.shape[0] // factor) * (z.shape[1] // factor) > max_points:
        factor += 1
    if factor > 1:
        nx, ny = z.shape[0] // factor, z.shape[1] // factor
        blocks = z[:nx * factor, :ny * factor].reshape(nx, factor, ny, factor)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # an all-empty block is NaN
            z = np.nanmean(blocks, axis=(1, 3)).astype(np.float32)
        fields["dx_m"] = np.float64(fields["dx_m"]) * factor
        fields["dy_m"] = np.float64(fields["dy_m"]) * factor
    write_bytes(target, lambda fh: np.savez_compressed(fh, z_m=z, reduced_by=np.int64(earlier * factor), **fields))
    return factor


def _copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as temporary:
        shutil.copyfile(source, temporary)


def export_results(study_dir: str | Path, out_dir: str | Path, max_map_points: int = MAX_MAP_POINTS) -> Path:
    """Copy the particle-free results of the finished study ``study_dir`` into ``out_dir`` and render
    layers.csv, strips.csv, figures/ and report.html there; returns the report's path.

    Files already in ``out_dir`` with other names (a README, the study file) are kept.
    """
    from powderbed.study.report import build_report
    from powderbed.study.tables import load_results

    study_dir, out_dir = Path(study_dir), Path(out_dir)
    if out_dir.resolve() == study_dir.resolve():
        raise ExportError(f"export target {out_dir} is the study folder itself: give another folder")
    results = load_results(study_dir)  # every layer finished, or a clear error naming them
    _copy(study_dir / STUDY_RECORD, out_dir / STUDY_RECORD)
    for layer in results.layers:
        run_dir = layer.directory.parent
        target = out_dir / LAYERS_DIR / layer.name
        for name in LAYER_FILES:
            if (run_dir / name).is_file():
                _copy(run_dir / name, target / name)
        for name in ANALYSIS_FILES:
            if (layer.directory / name).is_file():
                _copy(layer.directory / name, target / ANALYSIS_DIR / name)
        reduced_height_map(layer.directory / HEIGHT_MAP, target / ANALYSIS_DIR / HEIGHT_MAP, max_map_points)
    return build_report(out_dir)
