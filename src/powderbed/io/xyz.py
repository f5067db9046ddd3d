"""Extended XYZ (``.xyz``, ``.extxyz``) with a radius column.

Per frame: a line with the particle count N, a comment line of ``key=value`` pairs, N particle
lines. ``Properties=name:type:ncols:...`` (types S, R, I, L) names the columns; powderbed uses
``pos`` (3), ``radius`` / ``radii`` or ``diameter`` (1), ``id`` (1), ``velo`` / ``vel`` (3),
``omega`` / ``angular_velocities`` (3) and ignores the rest (e.g. ``species``). ``Lattice="ax ay
az bx by bz cx cy cz"`` (orthogonal only) with optional ``Origin="x y z"`` gives the box, ``pbc="F T
F"`` its periodicity, ``Time=`` the time (s). ``timestep`` selects the 0-based frame index.
"""

from __future__ import annotations

import math
import os
import shlex
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from powderbed.atomic import atomic_path
from powderbed.io._text import TextLines, assemble_frame, format_rows, parse_block, parse_integers, select_frame
from powderbed.io.frame import Box, ParticleFrame
from powderbed.io.units import length_scale

NAME = "xyz"
EXTENSIONS = (".xyz", ".extxyz")

# property name (lower case) -> canonical quantities of its components
_PROPERTIES = {
    "pos": ("x", "y", "z"), "positions": ("x", "y", "z"),
    "radius": ("radius",), "radii": ("radius",), "diameter": ("diameter",),
    "id": ("id",), "ids": ("id",),
    "velo": ("vx", "vy", "vz"), "vel": ("vx", "vy", "vz"), "velocities": ("vx", "vy", "vz"),
    "omega": ("omegax", "omegay", "omegaz"), "angular_velocities": ("omegax", "omegay", "omegaz"),
}
_TRUE = {"t", "true", "1"}
_FALSE = {"f", "false", "0"}


def sniff(head: bytes) -> bool:
    """True if the first line is a bare integer and the second carries Properties= or Lattice=."""
    lines = head.split(b"\n", 2)
    return len(lines) >= 2 and lines[0].strip().isdigit() and (b"Properties=" in lines[1] or b"Lattice=" in lines[1])


def _comment_pairs(lines: TextLines, line: int, text: str) -> dict[str, str]:
    try:
        tokens = shlex.split(text)
    except ValueError as exc:
        raise lines.error(f"comment line: {exc} (unbalanced quotes?)", line) from None
    pairs = {}
    for token in tokens:
        key, sep, value = token.partition("=")
        if sep:
            pairs[key.lower()] = value
    return pairs


def _columns(lines: TextLines, line: int, spec: str) -> tuple[list[str], dict[str, int]]:
    """All column labels and canonical quantity -> column index, from a Properties= string."""
    parts = spec.split(":")
    if len(parts) % 3:
        raise lines.error(f"Properties={spec!r} must be name:type:count triples", line)
    labels, used = [], {}
    for name, kind, count in zip(parts[0::3], parts[1::3], parts[2::3]):
        if kind not in ("S", "R", "I", "L") or not count.isdigit() or int(count) < 1:
            raise lines.error(f"Properties entry {name}:{kind}:{count} is invalid (type S/R/I/L, count >= 1)", line)
        quantities = _PROPERTIES.get(name.lower())
        if quantities is not None:
            if len(quantities) != int(count) or kind not in ("R", "I"):
                raise lines.error(f"property {name} must be numeric with {len(quantities)} column(s), found {kind}:{count}", line)
            for quantity in quantities:
                if quantity in used:
                    raise lines.error(f"property {name} given twice", line)
                used[quantity] = len(labels) + quantities.index(quantity)
        labels += [name if int(count) == 1 else f"{name}[{k}]" for k in range(int(count))]
    if not {"x", "y", "z"} <= used.keys():
        raise lines.error("Properties has no pos:R:3 column", line)
    if "radius" not in used and "diameter" not in used:
        raise lines.error("Properties has no radius:R:1 (or diameter) column; powderbed needs sphere radii", line)
    return labels, used


def _box(lines: TextLines, line: int, pairs: dict[str, str], scale: float) -> Box | None:
    if "lattice" not in pairs:
        return None
    try:
        cell = np.array([float(v) for v in pairs["lattice"].split()]).reshape(3, 3)
        origin = np.array([float(v) for v in pairs.get("origin", "0 0 0").split()]).reshape(3)
    except ValueError:
        raise lines.error("Lattice= needs 9 numbers and Origin= 3 numbers", line) from None
    if np.any(cell != np.diag(np.diag(cell))):
        raise lines.error("only orthogonal (diagonal) Lattice= boxes are supported", line)
    flags = pairs.get("pbc", "T T T").lower().split()
    if len(flags) != 3 or any(f not in _TRUE | _FALSE for f in flags):
        raise lines.error(f"pbc={pairs.get('pbc')!r} must be three of T/F", line)
    try:
        return Box(origin * scale, (origin + np.diag(cell)) * scale, [f in _TRUE for f in flags])
    except ValueError as exc:
        raise lines.error(f"Lattice=: {exc}", line) from None


def _frames(path: Path, units, box: Box | None) -> Iterator[ParticleFrame]:
    scale = length_scale(units)
    with TextLines(path) as lines:
        index = 0
        while (row := lines.next()) is not None:
            if not row[1].strip():
                continue
            count = row[1].strip()
            if not count.isdigit():
                raise lines.error(f"expected the particle count of a frame, found {count[:40]!r}", row[0])
            n = int(count)
            comment_line, comment = lines.expect("the XYZ comment line")
            pairs = _comment_pairs(lines, comment_line, comment)
            if "properties" not in pairs:
                raise lines.error("no Properties= (plain XYZ has no radius; write extended XYZ with radius:R:1)", comment_line)
            labels, used = _columns(lines, comment_line, pairs["properties"])
            rows = []
            for k in range(n):
                particle = lines.next()
                if particle is None:
                    raise lines.error(f"frame says {n} particles but the file ends after {k} (truncated?)", lines.number)
                rows.append(particle)
            quantities = list(used)
            data = parse_block(path, rows, labels, usecols=[used[q] for q in quantities])
            columns = dict(zip(quantities, data.T))
            if "id" in used:
                columns["id"] = parse_integers(path, rows, used["id"], "id")
            try:
                time = float(pairs.get("time", "nan"))
            except ValueError:
                raise lines.error(f"Time={pairs['time']!r} is not a number", comment_line) from None
            metadata = {"source": {"format": NAME, "path": str(path), "frame": index, "units": units or "m"}}
            yield assemble_frame(path, columns, np.array([r[0] for r in rows]), scale, box,
                                 _box(lines, comment_line, pairs, scale), time, metadata)
            index += 1


def iter_frames(path: str | os.PathLike, units=None, box: Box | None = None) -> Iterator[ParticleFrame]:
    """Yield every frame, in SI units."""
    yield from _frames(Path(path), units, box)


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None) -> ParticleFrame:
    """Read frame number ``timestep`` (0-based; None: the last), in SI units."""
    return select_frame(path, _frames(Path(path), units, box), timestep,
                        key=lambda index, frame: index, key_name="frame index")


def write(frame: ParticleFrame, path: str | os.PathLike) -> None:
    """Write ``frame`` as one extended-XYZ frame (SI, species ``P``), atomically."""
    frame.validate()
    lengths = frame.box.lengths.tolist()
    lattice = " ".join(repr(v) for v in np.diag(lengths).ravel().tolist())
    properties = "species:S:1:id:I:1:pos:R:3:radius:R:1"
    values = [frame.positions, frame.radii[:, None]]
    for name, array in (("velo", frame.velocities), ("omega", frame.angular_velocities)):
        if array is not None:
            properties += f":{name}:R:3"
            values.append(array)
    comment = (f'Lattice="{lattice}" Origin="{" ".join(repr(v) for v in frame.box.lo.tolist())}" '
               f'pbc="{" ".join("T" if p else "F" for p in frame.box.periodic)}" Properties={properties}')
    if math.isfinite(frame.time):
        comment += f" Time={frame.time!r}"
    with atomic_path(path) as temporary, open(temporary, "w", encoding="utf-8") as f:
        f.write(f"{len(frame)}\n{comment}\n" + format_rows(np.hstack(values), leading=(frame.ids,), prefix="P "))
