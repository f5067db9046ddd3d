"""YADE sphere text exports (``yade.export.text`` / ``textExt``).

A first line ``#format x_y_z_r`` (or ``x_y_z_r_matId``, ``id_x_y_z_r_matId``) names the columns;
further ``#`` lines are comments; then one sphere per line, tab or space separated. Without a
``#format`` line the columns are ``x y z r``. YADE stores no box: pass box= (the default is the
spheres' bounding box, non-periodic). Writing uses ``x_y_z_r``, numbers in their shortest exact form.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from powderbed.atomic import atomic_path
from powderbed.io._text import TextLines, assemble_frame, format_rows, parse_block, parse_integers
from powderbed.io.frame import Box, ParticleFrame
from powderbed.io.units import length_scale

NAME = "yade"
EXTENSIONS = (".yade", ".yade.txt")
# YADE textExt format name -> column names (canonical quantities, "matId" ignored)
LAYOUTS = {
    "x_y_z_r": ["x", "y", "z", "radius"],
    "x_y_z_r_matId": ["x", "y", "z", "radius", "matId"],
    "id_x_y_z_r_matId": ["id", "x", "y", "z", "radius", "matId"],
}


def sniff(head: bytes) -> bool:
    """True if the file starts with YADE's ``#format`` line."""
    return head.startswith(b"#format ")


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None) -> ParticleFrame:
    """Read a YADE sphere export, in SI units (lengths in ``units``, default m)."""
    if timestep not in (None, 0):
        raise ValueError(f"{path}: a YADE text export holds one frame; timestep must be None or 0, got {timestep}")
    path = Path(path)
    scale = length_scale(units)
    layout = "x_y_z_r"
    with TextLines(path) as lines:
        first = lines.next()
        if first is not None and first[1].startswith("#format"):
            fields = first[1].split()
            if len(fields) != 2 or fields[1] not in LAYOUTS:
                raise lines.error(f"unsupported YADE format line {first[1].strip()!r}; supported: {', '.join(LAYOUTS)}", first[0])
            layout = fields[1]
        elif first is not None:
            lines.push_back(first)
        rows = list(lines.content_rows())
    names = LAYOUTS[layout]
    data = parse_block(path, rows, names)
    columns = {name: data[:, k] for k, name in enumerate(names) if name != "matId"}
    if "id" in columns:
        columns["id"] = parse_integers(path, rows, names.index("id"), "id")
    metadata = {"source": {"format": NAME, "path": str(path), "layout": layout, "units": units or "m"}}
    return assemble_frame(path, columns, np.array([r[0] for r in rows]), scale, box, None, float("nan"), metadata)


def write(frame: ParticleFrame, path: str | os.PathLike) -> None:
    """Write ``frame`` as ``#format x_y_z_r`` (SI), atomically."""
    frame.validate()
    with atomic_path(path) as temporary, open(temporary, "w", encoding="utf-8") as f:
        f.write("#format x_y_z_r\n" + format_rows(np.hstack([frame.positions, frame.radii[:, None]]), delimiter="\t"))
