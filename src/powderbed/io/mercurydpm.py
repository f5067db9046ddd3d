"""MercuryDPM ``.data`` files (3-D).

Per time step, one header line ``N time xmin ymin zmin xmax ymax zmax``, then N particle lines
``x y z vx vy vz rad qx qy qz omex omey omez xi`` (xi: species index by default), whitespace
separated (MercuryDPM documentation, "Understanding the output files"). The format stores no
ids (particles are numbered 0..N-1 in file order) and no periodicity (pass box= to declare it).
2-D files (6-value header) are rejected. ``timestep`` selects the 0-based frame index.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from powderbed.atomic import atomic_path
from powderbed.io._text import TextLines, assemble_frame, format_rows, parse_block, select_frame
from powderbed.io.frame import Box, ParticleFrame
from powderbed.io.units import length_scale

NAME = "mercurydpm"
EXTENSIONS = (".data",)
HEADER = ["N", "time", "xmin", "ymin", "zmin", "xmax", "ymax", "zmax"]
COLUMNS = ["x", "y", "z", "vx", "vy", "vz", "rad", "qx", "qy", "qz", "omex", "omey", "omez", "xi"]


def sniff(head: bytes) -> bool:
    """True if the first line has 8 numbers with an integer count and the second 14 numbers."""
    lines = head.split(b"\n", 2)
    if len(lines) < 3:
        return False
    try:
        header = [float(v) for v in lines[0].split()]
        first = [float(v) for v in lines[1].split()]
    except ValueError:
        return False
    return len(header) == 8 and header[0].is_integer() and len(first) == len(COLUMNS)


def _frames(path: Path, units, box: Box | None) -> Iterator[ParticleFrame]:
    scale = length_scale(units)
    with TextLines(path) as lines:
        index = 0
        while (row := lines.next()) is not None:
            if not row[1].strip():
                continue
            fields = row[1].split()
            if len(fields) == 6:
                raise lines.error("2-D MercuryDPM data (6-value header) is not supported: powderbed needs 3-D layers", row[0])
            header = parse_block(path, [row], HEADER)[0]
            n = header[0]
            if not n.is_integer() or n < 0:
                raise lines.error(f"particle count N must be a non-negative integer, found {fields[0]!r}", row[0])
            n = int(n)
            rows = []
            for k in range(n):
                particle = lines.next()
                if particle is None:
                    raise lines.error(f"header says N = {n} particles but the file ends after {k} (truncated?)", lines.number)
                rows.append(particle)
            data = parse_block(path, rows, COLUMNS)
            try:
                file_box = Box(header[2:5] * scale, header[5:8] * scale, [False, False, False])
            except ValueError as exc:
                raise lines.error(f"header domain: {exc}", row[0]) from None
            columns = dict(zip(("x", "y", "z", "vx", "vy", "vz", "radius"), data[:, :7].T))
            columns.update(zip(("omegax", "omegay", "omegaz"), data[:, 10:13].T))
            metadata = {"source": {"format": NAME, "path": str(path), "frame": index, "units": units or "m"}}
            yield assemble_frame(path, columns, np.array([r[0] for r in rows]), scale, box, file_box,
                                 float(header[1]), metadata)
            index += 1


def iter_frames(path: str | os.PathLike, units=None, box: Box | None = None) -> Iterator[ParticleFrame]:
    """Yield every time step of a ``.data`` file, in SI units."""
    yield from _frames(Path(path), units, box)


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None) -> ParticleFrame:
    """Read frame number ``timestep`` (0-based; None: the last), in SI units."""
    return select_frame(path, _frames(Path(path), units, box), timestep,
                        key=lambda index, frame: index, key_name="frame index")


def write(frame: ParticleFrame, path: str | os.PathLike) -> None:
    """Write ``frame`` as a one-step MercuryDPM ``.data`` file (SI; orientation 0, species 0), atomically."""
    frame.validate()
    n = len(frame)
    zeros = np.zeros((n, 3))
    velocities = frame.velocities if frame.velocities is not None else zeros
    angular = frame.angular_velocities if frame.angular_velocities is not None else zeros
    table = np.hstack([frame.positions, velocities, frame.radii[:, None], zeros, angular])
    time = frame.time if np.isfinite(frame.time) else 0.0
    header = " ".join([str(n), repr(float(time))] + [repr(v) for v in [*frame.box.lo.tolist(), *frame.box.hi.tolist()]])
    with atomic_path(path) as temporary, open(temporary, "w", encoding="utf-8") as f:
        f.write(header + "\n" + format_rows(table, trailing=(np.zeros(n, dtype=np.int64),)))
