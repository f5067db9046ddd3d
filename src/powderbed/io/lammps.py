"""LAMMPS / LIGGGHTS ``dump custom`` text files (``.dump``, ``.lammpstrj``, ``.liggghts``).

Reading: any column order; positions from ``x y z`` (wrapped), ``xu yu zu`` (unwrapped; wrapped
back into periodic directions), ``xs ys zs`` or ``xsu ysu zsu`` (scaled by the box); ``radius`` or
``diameter``; optional ``id``, ``vx vy vz``, ``omegax omegay omegaz``; other columns (type, fx,
c_*, element names, ...) are ignored and not parsed. The header's box bounds and periodicity flags (``pp ff pp``) give the Box.
A shrink-wrapped face (``s`` or ``m``) is moved out to the farthest atom centre beyond it: LAMMPS
updates such a face only when it rebuilds its neighbour lists, so a dump written in between can
show an atom slightly outside the box it prints.
``ITEM: UNITS`` (dump_modify units yes) sets the unit style (si, cgs, micro, nano) and ``ITEM: TIME``
(dump_modify time yes) the time; without it the time is NaN (unknown) and the step is in
``metadata["timestep"]``. Orthogonal boxes only.

Writing: ``ITEM: UNITS si``, ``ITEM: TIME``, the box with ``pp``/``ff`` flags and
``id type x y z radius [vx vy vz] [omegax omegay omegaz]`` in SI, numbers in their shortest exact form.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from powderbed.atomic import atomic_path
from powderbed.io._text import TextLines, assemble_frame, format_rows, parse_block, parse_integers, select_frame
from powderbed.io.frame import Box, ParticleFrame
from powderbed.io.units import length_scale

NAME = "lammps"
EXTENSIONS = (".dump", ".lammpstrj", ".liggghts", ".dump.txt")

# LAMMPS unit style -> (m per length unit, s per time unit)
UNIT_STYLES = {"si": (1.0, 1.0), "cgs": (1e-2, 1.0), "micro": (1e-6, 1e-6), "nano": (1e-9, 1e-9)}

# canonical quantity -> LAMMPS attribute names, most preferred first (per axis for positions)
_POSITION_NAMES = {axis: (axis, f"{axis}u", f"{axis}s", f"{axis}su") for axis in "xyz"}
_OTHER_NAMES = {
    "id": ("id",), "radius": ("radius",), "diameter": ("diameter",),
    "vx": ("vx",), "vy": ("vy",), "vz": ("vz",),
    "omegax": ("omegax",), "omegay": ("omegay",), "omegaz": ("omegaz",),
}


def sniff(head: bytes) -> bool:
    """True if the file starts with a dump ITEM header."""
    first = head.lstrip().split(b"\n", 1)[0].strip()
    return first in (b"ITEM: TIMESTEP", b"ITEM: TIME", b"ITEM: UNITS")


def _single_value(lines: TextLines, item: str, kind):
    line, text = lines.expect(f"the value of ITEM: {item}")
    try:
        return kind(text.strip())
    except ValueError:
        raise lines.error(f"ITEM: {item} must be followed by one {kind.__name__}, found {text.strip()!r}", line) from None


def _read_box(lines: TextLines, header_line: int, flags_text: str) -> tuple[Box, np.ndarray]:
    """(the box, (3, 2) bool: which faces, lo and hi per axis, are shrink-wrapped: flag s or m)."""
    flags = flags_text.split()
    if len(flags) == 6 and flags[:3] == ["xy", "xz", "yz"]:
        raise lines.error("triclinic boxes are not supported (powderbed boxes are orthogonal)", header_line)
    if len(flags) not in (0, 3):
        raise lines.error(f"BOX BOUNDS needs three boundary flags like 'pp ff pp', found {flags_text.strip()!r}", header_line)
    for flag in flags:
        if len(flag) != 2 or any(c not in "pfsm" for c in flag) or (("p" in flag) and flag != "pp"):
            raise lines.error(f"invalid boundary flag {flag!r} (expected pp, ff, ss, mm, fs, ...)", header_line)
    rows = [lines.expect("a BOX BOUNDS line (lo hi)") for _ in range(3)]
    bounds = parse_block(lines.path, rows, ["lo", "hi"])
    periodic = [flag == "pp" for flag in flags] if flags else [False, False, False]
    shrink = np.array([[c in "sm" for c in flag] for flag in flags] if flags else [[False, False]] * 3)
    try:
        return Box(bounds[:, 0], bounds[:, 1], periodic), shrink
    except ValueError as exc:
        raise lines.error(str(exc), rows[0][0]) from None


def _enclosing_shrink_wrapped(box: Box, shrink: np.ndarray, columns: dict[str, np.ndarray]) -> Box:
    """``box`` (file units) with each shrink-wrapped face moved out to the farthest centre beyond it."""
    lo, hi = np.array(box.lo, dtype=np.float64), np.array(box.hi, dtype=np.float64)
    for axis, name in enumerate("xyz"):
        values = columns.get(name)
        if values is None or not len(values):
            continue
        if shrink[axis, 0]:
            lo[axis] = min(lo[axis], float(np.min(values)))
        if shrink[axis, 1]:
            hi[axis] = max(hi[axis], float(np.max(values)))
    if np.array_equal(lo, box.lo) and np.array_equal(hi, box.hi):
        return box
    return Box(lo, hi, box.periodic)


def _column_map(lines: TextLines, line: int, names: list[str]) -> dict[str, tuple[int, str]]:
    """Canonical quantity -> (column index, LAMMPS name) for the columns powderbed uses."""
    used = {}
    for quantity, candidates in {**_POSITION_NAMES, **_OTHER_NAMES}.items():
        for candidate in candidates:
            if candidate in names:
                if names.count(candidate) > 1:
                    raise lines.error(f"column {candidate!r} appears more than once", line)
                used[quantity] = (names.index(candidate), candidate)
                break
    missing = [axis for axis in "xyz" if axis not in used]
    if missing:
        raise lines.error(
            f"no position column for {', '.join(missing)} (need x/xu/xs/xsu per axis); columns are: {' '.join(names)}", line)
    if "radius" not in used and "diameter" not in used:
        raise lines.error(
            f"no radius or diameter column; add 'radius' to the dump custom command. Columns are: {' '.join(names)}", line)
    return used


def _frames(path: Path, units, box: Box | None) -> Iterator[ParticleFrame]:
    user_scale = None if units is None else length_scale(units)
    style = None
    with TextLines(path) as lines:
        previous_count = None
        while True:
            time = math.nan
            timestep = None
            n_atoms = None
            file_box = None
            shrink = None
            row = lines.next()
            if row is None:
                return
            while True:
                line, text = row
                if not text.startswith("ITEM:"):
                    hint = "" if previous_count is None else f" (more atom lines than NUMBER OF ATOMS = {previous_count}?)"
                    raise lines.error(f"expected an ITEM: line, found {text.strip()[:40]!r}{hint}", line)
                item = text[5:].strip()
                if item == "UNITS":
                    style = _single_value(lines, "UNITS", str)
                elif item == "TIME":
                    time = _single_value(lines, "TIME", float)
                elif item == "TIMESTEP":
                    timestep = _single_value(lines, "TIMESTEP", int)
                elif item == "NUMBER OF ATOMS":
                    n_atoms = _single_value(lines, "NUMBER OF ATOMS", int)
                    if n_atoms < 0:
                        raise lines.error(f"NUMBER OF ATOMS must be >= 0, found {n_atoms}", line + 1)
                elif item.startswith("BOX BOUNDS"):
                    file_box, shrink = _read_box(lines, line, item[len("BOX BOUNDS"):])
                elif item.startswith("ATOMS"):
                    break
                else:
                    raise lines.error(f"unknown dump section {text.strip()!r}", line)
                row = lines.expect("the next ITEM: line")
            for name, value in (("TIMESTEP", timestep), ("NUMBER OF ATOMS", n_atoms), ("BOX BOUNDS", file_box)):
                if value is None:
                    raise lines.error(f"frame has no ITEM: {name} before ITEM: ATOMS", line)
            names = item[len("ATOMS"):].split()
            used = _column_map(lines, line, names)
            rows = []
            for k in range(n_atoms):
                row = lines.next()
                if row is None or row[1].startswith("ITEM:"):
                    raise lines.error(
                        f"NUMBER OF ATOMS is {n_atoms} but only {k} atom lines follow"
                        + (" (file truncated?)" if row is None else ""), lines.number if row is None else row[0])
                rows.append(row)
            quantities = list(used)
            data = parse_block(path, rows, names, usecols=[used[q][0] for q in quantities])
            previous_count = n_atoms
            if style is not None and style not in UNIT_STYLES and user_scale is None:
                raise lines.error(
                    f"dump declares LAMMPS units {style!r}; powderbed converts si, cgs, micro, nano: "
                    "pass units= (CLI --units) with the length unit")
            metres, seconds = UNIT_STYLES.get(style, (1.0, 1.0))
            scale = user_scale if user_scale is not None else metres
            if user_scale is not None:
                seconds = 1.0
            reference = box if box is not None else Box(file_box.lo * scale, file_box.hi * scale, file_box.periodic)
            columns = {}
            for k, quantity in enumerate(quantities):
                name = used[quantity][1]
                values = data[:, k]
                if quantity in "xyz":
                    axis = "xyz".index(quantity)
                    lo, length = file_box.lo[axis], file_box.lengths[axis]
                    if "s" in name:
                        values = lo + values * length
                    if "u" in name and reference.periodic[axis]:
                        ref_lo, ref_length = reference.lo[axis] / scale, reference.lengths[axis] / scale
                        values = ref_lo + np.mod(values - ref_lo, ref_length)
                columns[quantity] = values
            file_box = _enclosing_shrink_wrapped(file_box, shrink, columns)
            frame_box_si = Box(file_box.lo * scale, file_box.hi * scale, file_box.periodic)
            if "id" in used:
                columns["id"] = parse_integers(path, rows, used["id"][0], "id")
            metadata = {
                "timestep": timestep,
                "source": {"format": NAME, "path": str(path), "timestep": timestep, "units": style or units or "m",
                           "columns": names},
            }
            yield assemble_frame(
                path, columns, np.array([r[0] for r in rows], dtype=np.int64), scale, box, frame_box_si,
                time * seconds, metadata, velocity_scale=scale / seconds, angular_scale=1.0 / seconds)


def iter_frames(path: str | os.PathLike, units=None, box: Box | None = None) -> Iterator[ParticleFrame]:
    """Yield every frame of a dump, in SI units."""
    yield from _frames(Path(path), units, box)


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None) -> ParticleFrame:
    """Read the frame whose TIMESTEP is ``timestep`` (None: the last one), in SI units."""
    return select_frame(path, _frames(Path(path), units, box), timestep,
                        key=lambda index, frame: frame.metadata["timestep"], key_name="TIMESTEP")


def write(frame: ParticleFrame, path: str | os.PathLike) -> None:
    """Write ``frame`` as a one-frame LAMMPS dump (SI, ``units si``), atomically."""
    frame.validate()
    columns = ["id", "type", "x", "y", "z", "radius"]
    values = [frame.positions, frame.radii[:, None]]
    if frame.velocities is not None:
        columns += ["vx", "vy", "vz"]
        values.append(frame.velocities)
    if frame.angular_velocities is not None:
        columns += ["omegax", "omegay", "omegaz"]
        values.append(frame.angular_velocities)
    timestep = frame.metadata.get("timestep", 0)
    if not isinstance(timestep, (int, np.integer)) or isinstance(timestep, bool):
        timestep = 0
    header = ["ITEM: UNITS", "si"]
    if math.isfinite(frame.time):
        header += ["ITEM: TIME", repr(float(frame.time))]
    header += ["ITEM: TIMESTEP", str(int(timestep)), "ITEM: NUMBER OF ATOMS", str(len(frame)),
               "ITEM: BOX BOUNDS " + " ".join("pp" if p else "ff" for p in frame.box.periodic)]
    header += [f"{lo!r} {hi!r}" for lo, hi in zip(frame.box.lo.tolist(), frame.box.hi.tolist())]
    header.append("ITEM: ATOMS " + " ".join(columns))
    body = format_rows(np.hstack(values), leading=(frame.ids, np.ones(len(frame), dtype=np.int64)))
    with atomic_path(path) as temporary, open(temporary, "w", encoding="utf-8") as f:
        f.write("\n".join(header) + "\n" + body)
