"""Generic particle tables: CSV (``,`` or ``;``) or whitespace separated, one sphere per row.

Columns are named by a header (the first line without numbers, or else the last number-free ``#``
comment before the data with one name per column) or by the ``columns=`` option:

- a list / comma-separated string with one name per column, e.g. ``"x,y,z,r"`` (``-`` skips a column);
- a mapping quantity -> header name or 0-based column index, e.g. ``{"radius": "R_um", "x": 0}``.

Names are matched case-insensitively, ignoring a unit suffix in brackets (``x [um]``), against
``id, x, y, z, radius (r, rad), diameter (d, diam), vx vy vz (v_x ...), omegax omegay omegaz
(wx ..., omega_x ...)``; other header columns are ignored. Units come from ``units=`` (default m);
tables store no box (pass box=; default the spheres' bounding box) and no time (NaN).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from powderbed.atomic import atomic_path
from powderbed.io._text import QUANTITIES, TextLines, assemble_frame, format_rows, parse_block, parse_integers
from powderbed.io.errors import FormatError
from powderbed.io.frame import Box, ParticleFrame
from powderbed.io.units import length_scale

NAME = "table"
EXTENSIONS = (".csv", ".tsv", ".txt", ".dat")
SKIP = "-"

_ALIASES = {q: q for q in QUANTITIES}
_ALIASES.update({"ids": "id", "particle_id": "id", "r": "radius", "rad": "radius", "radii": "radius",
                 "d": "diameter", "diam": "diameter"})
for _axis in "xyz":
    _ALIASES.update({f"pos_{_axis}": _axis, f"position_{_axis}": _axis, f"v_{_axis}": f"v{_axis}",
                     f"vel_{_axis}": f"v{_axis}", f"velocity_{_axis}": f"v{_axis}", f"w{_axis}": f"omega{_axis}",
                     f"omega_{_axis}": f"omega{_axis}", f"angular_velocity_{_axis}": f"omega{_axis}"})


def sniff(head: bytes) -> bool:
    """Tables have no signature: they are chosen by extension or format='table'."""
    return False


def canonical(name: str) -> str | None:
    """The quantity a column name stands for (None if it is not one powderbed uses)."""
    key = re.sub(r"\s*[\[(].*[\])]\s*$", "", name.strip().strip('"').strip("'")).strip().lower()
    return _ALIASES.get(key)


def _splitter(text: str):
    for delimiter in (",", ";"):
        if delimiter in text:
            return lambda line, d=delimiter: [field.strip() for field in line.split(d)]
    return str.split


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _mapping(path: Path, line: int | None, header: list[str] | None, n_columns: int, columns) -> dict[str, int]:
    """Canonical quantity -> column index."""
    if isinstance(columns, str):
        columns = [c.strip() for c in columns.split(",")]
    used: dict[str, int] = {}

    def claim(quantity: str | None, name, index: int) -> None:
        if quantity is None:
            raise ValueError(f"{path}: unknown column name {name!r}; use one of {', '.join(QUANTITIES)} "
                             f"(or aliases like r, d, wx) or '{SKIP}' to skip a column")
        if quantity in used:
            raise FormatError(path, f"two columns give {quantity} ({name!r} and column {used[quantity]})", line)
        used[quantity] = index

    if columns is None:
        if header is None:
            raise FormatError(path, "no header line naming the columns: pass columns= (CLI --columns x,y,z,radius), "
                                    "or --from yade for YADE x y z r exports")
        for index, name in enumerate(header):
            quantity = canonical(name)
            if quantity is not None:
                claim(quantity, name, index)
    elif isinstance(columns, dict):
        for key, where in columns.items():
            quantity = canonical(str(key))
            if isinstance(where, (int, np.integer)):
                if not 0 <= where < n_columns:
                    raise FormatError(path, f"column index {where} for {key!r} is outside 0..{n_columns - 1}", line)
                index = int(where)
            else:
                names = [h.strip().strip('"') for h in header] if header is not None else []
                if where not in names:
                    raise FormatError(path, f"no column named {where!r} for {key!r}; the header has: {', '.join(names) or 'no header'}", line)
                index = names.index(where)
            claim(quantity, key, index)
    else:
        names = list(columns)
        if len(names) != n_columns:
            raise FormatError(path, f"columns= names {len(names)} columns but the file has {n_columns}", line)
        for index, name in enumerate(names):
            if name != SKIP:
                claim(canonical(name), name, index)
    return used


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None,
         columns=None) -> ParticleFrame:
    """Read a particle table, in SI units (lengths in ``units``, default m)."""
    if timestep not in (None, 0):
        raise ValueError(f"{path}: a table holds one frame; timestep must be None or 0, got {timestep}")
    path = Path(path)
    scale = length_scale(units)
    header, header_line, commented, rows = None, None, [], []
    with TextLines(path) as lines:
        while (row := lines.next()) is not None:
            text = row[1].strip()
            if not text:
                continue
            if text.startswith("#"):
                body = text.lstrip("#").strip()
                tokens = _splitter(body)(body)
                if not rows and tokens and not any(_is_number(t) for t in tokens):
                    commented.append((row[0], tokens))
                continue
            if not rows and header is None:
                tokens = _splitter(text)(text)
                if not any(_is_number(t) for t in tokens):
                    header, header_line = tokens, row[0]
                    continue
            rows.append(row)
    if header is None and rows:
        # a commented header is the last number-free comment before the data with as many names as columns
        width = len(_splitter(rows[0][1])(rows[0][1]))
        for line, tokens in reversed(commented):
            if len(tokens) == width:
                header, header_line = tokens, line
                break
    if header is not None:
        header = [t.strip('"').strip("'") for t in header]
    if not rows:
        raise FormatError(path, "no data rows")
    split = _splitter(rows[0][1])
    n_columns = len(header) if header is not None else len(split(rows[0][1]))
    names = header if header is not None else [f"column {k}" for k in range(n_columns)]
    used = _mapping(path, header_line, header, n_columns, columns)
    quantities = list(used)
    data = parse_block(path, rows, names, split=split, usecols=[used[q] for q in quantities])
    values = dict(zip(quantities, data.T))
    if "id" in used:
        values["id"] = parse_integers(path, rows, used["id"], names[used["id"]], split=split)
    metadata = {"source": {"format": NAME, "path": str(path), "units": units or "m",
                           "columns": {q: names[used[q]] for q in quantities}}}
    return assemble_frame(path, values, np.array([r[0] for r in rows]), scale, box, None,
                          float("nan"), metadata)


def write(frame: ParticleFrame, path: str | os.PathLike) -> None:
    """Write ``frame`` as a table with a header (SI; ``,`` for .csv, else spaces), atomically."""
    frame.validate()
    names = ["id", "x", "y", "z", "radius"]
    values = [frame.positions, frame.radii[:, None]]
    if frame.velocities is not None:
        names += ["vx", "vy", "vz"]
        values.append(frame.velocities)
    if frame.angular_velocities is not None:
        names += ["omegax", "omegay", "omegaz"]
        values.append(frame.angular_velocities)
    delimiter = "," if Path(path).suffix.lower() == ".csv" else " "
    with atomic_path(path) as temporary, open(temporary, "w", encoding="utf-8") as f:
        f.write(delimiter.join(names) + "\n" + format_rows(np.hstack(values), leading=(frame.ids,), delimiter=delimiter))
