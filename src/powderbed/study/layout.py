"""Where a study keeps its files: the one place the runner, the tables and the report take names from.

Layout of STUDY_DIR::

    study.json                    the resolved study (layers, d_ref, options, texts) the report reads
    layers/<name>/                one layer = one run directory (powderbed.scenarios.rundir)
    layers/<name>/layer.json      the layer's record: config hashes, state, particle count, wall times
    layers/<name>/analysis/       write_layer_analysis output (metrics.json, strips.csv, distributions.npz)
    layers.csv, strips.csv, figures/, report.html   the aggregate (see powderbed.study.report)
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from powderbed.atomic import write_json

LAYER_RECORD = "layer.json"
STUDY_RECORD = "study.json"
ANALYSIS_DIR = "analysis"
LAYERS_DIR = "layers"


def layer_dir(study_dir: str | os.PathLike, name: str) -> Path:
    """The run directory of layer ``name``."""
    return Path(study_dir) / LAYERS_DIR / name


def read_record(directory: str | os.PathLike) -> dict | None:
    """The layer record in ``directory`` or None when there is none."""
    path = Path(directory) / LAYER_RECORD
    if not path.is_file():
        return None
    return json.loads(path.read_text())


def write_record(directory: str | os.PathLike, record: dict) -> Path:
    """Store a layer record atomically (a killed worker never leaves half of one)."""
    return write_json(Path(directory) / LAYER_RECORD, record)


def write_study_json(study_dir: str | os.PathLike, data: dict) -> Path:
    """Store the resolved study (study.json) atomically."""
    return write_json(Path(study_dir) / STUDY_RECORD, data)
