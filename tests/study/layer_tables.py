"""A study folder holding only a constructed layers.csv, for the bench comparison scripts' tests."""

from __future__ import annotations

import csv
from pathlib import Path


def study_with_layers(path: Path, rows: list[dict]) -> Path:
    """Create the folder ``path`` with a layers.csv of ``rows`` (the first row's keys are the columns)."""
    path.mkdir()
    with (path / "layers.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path
