"""One entry point for every particle file format: pick the module by content, then extension.

Each format module exposes ``NAME``, ``EXTENSIONS``, ``sniff(head: bytes) -> bool`` and some of
``read(path, units, box, timestep, **options)``, ``iter_frames(path, units, box, **options)``
and ``write(frame, path)``.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from powderbed.io import hdf5, lammps, mercurydpm, table, vtk, xyz, yade
from powderbed.io.errors import FormatError
from powderbed.io.frame import Box, ParticleFrame

_SNIFF_BYTES = 4096

# sniffing order: the most specific signatures first
FORMATS: dict[str, ModuleType] = {module.NAME: module for module in (hdf5, lammps, yade, xyz, mercurydpm, table, vtk)}


def _by_name(name: str, path) -> ModuleType:
    key = name.strip().lower()
    if key not in FORMATS:
        raise ValueError(f"{path}: unknown format {name!r}; known formats: {', '.join(sorted(FORMATS))}")
    return FORMATS[key]


def _by_extension(path: Path) -> ModuleType | None:
    name = path.name.lower()
    for module in FORMATS.values():
        if any(name.endswith(ext) for ext in module.EXTENSIONS):
            return module
    return None


def detect_format(path: str | os.PathLike) -> str:
    """Name of the format of an existing file: by content first, then by extension.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: neither content nor extension identifies a format (names the choices).
    """
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(_SNIFF_BYTES)
    for module in FORMATS.values():
        if module.sniff(head):
            return module.NAME
    module = _by_extension(path)
    if module is None:
        raise ValueError(
            f"{path}: cannot tell the file format from its content or extension; "
            f"pass format= (CLI: --from) with one of {', '.join(sorted(FORMATS))}"
        )
    return module.NAME


def _reader(path: Path, format: str | None, options: dict) -> ModuleType:
    module = _by_name(format, path) if format is not None else FORMATS[detect_format(path)]
    if not hasattr(module, "read"):
        raise ValueError(f"{path}: format {module.NAME!r} cannot be read")
    accepted = set(inspect.signature(module.read).parameters) - {"path", "units", "box", "timestep"}
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise ValueError(f"{path}: option {', '.join(unknown)} does not apply to format {module.NAME!r}"
                         + (f" (it accepts {', '.join(sorted(accepted))})" if accepted else ""))
    return module


def read_frame(
    path: str | os.PathLike,
    format: str | None = None,
    units: str | float | None = None,
    box: Box | None = None,
    timestep: int | None = None,
    **options,
) -> ParticleFrame:
    """Read one particle configuration from any supported file, in SI units.

    Args:
        path: the file.
        format: format name (see ``FORMATS``); None detects it from content / extension.
        units: length unit of the file ('m', 'mm', 'um', ... or metres per unit); None: the
            unit the file declares, else metres. Velocities are taken as length unit per second.
        box: a Box (SI) that replaces the file's box, or supplies one where the format has none.
        timestep: which frame of a multi-frame file (LAMMPS: the TIMESTEP value; other formats:
            0-based frame index); None: the last frame.
        **options: format-specific (e.g. ``columns=`` for tables).

    Raises:
        FormatError: the file is malformed (message names file, line and problem).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    frame = _reader(path, format, options).read(path, units=units, box=box, timestep=timestep, **options)
    _checked(frame, path)
    return frame


def _checked(frame: ParticleFrame, path: Path) -> None:
    """Every frame read is valid: finite centres inside the box (open axes), positive radii, unique ids."""
    try:
        frame.validate()
    except ValueError as exc:
        raise FormatError(path, str(exc)) from None


def iter_frames(
    path: str | os.PathLike,
    format: str | None = None,
    units: str | float | None = None,
    box: Box | None = None,
    **options,
) -> Iterator[ParticleFrame]:
    """Yield every frame of a (possibly multi-frame) file in order, in SI units."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    module = _reader(path, format, options)
    frames = (module.iter_frames(path, units=units, box=box, **options) if hasattr(module, "iter_frames")
              else [module.read(path, units=units, box=box, timestep=None, **options)])
    for frame in frames:
        _checked(frame, path)
        yield frame


def write_frame(frame: ParticleFrame, path: str | os.PathLike, format: str | None = None) -> Path:
    """Write ``frame`` to ``path`` in ``format`` (None: from the extension); returns the path written."""
    path = Path(path)
    if format is not None:
        module = _by_name(format, path)
    else:
        module = _by_extension(path)
        if module is None:
            writable = {m.NAME: m.EXTENSIONS for m in FORMATS.values() if hasattr(m, "write")}
            raise ValueError(
                f"{path}: cannot tell the output format from the extension; pass format= (CLI: --to) "
                f"or use one of {writable}"
            )
    if not hasattr(module, "write"):
        raise ValueError(f"{path}: format {module.NAME!r} cannot be written")
    module.write(frame, path)
    return path
