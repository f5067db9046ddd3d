"""powderbed's own HDF5 particle file (``.h5``).

Layout (every dataset carries a ``units`` attribute; all values SI, float64 unless noted):

======================================  ===========  =====================================
path                                    units        content
======================================  ===========  =====================================
``/particles/positions``  (N, 3)        ``m``        sphere centres
``/particles/radii``      (N,)          ``m``        sphere radii
``/particles/ids``        (N,) int64    ``1``        particle ids
``/particles/velocities`` (N, 3)        ``m/s``      optional
``/particles/angular_velocities`` (N,3) ``rad/s``    optional
``/box/lo``, ``/box/hi``  (3,)          ``m``        box corners
``/box/periodic``         (3,) bool     ``1``        periodicity along x, y, z
``/time``                 scalar        ``s``        simulated time (NaN: unknown)
======================================  ===========  =====================================

Root attributes: ``format`` = ``"powderbed.frame"``, ``format_version`` = 1,
``powderbed_version``, ``n_particles``, and ``seed`` when ``metadata["seed"]`` is an integer.
``/metadata`` is a group whose attribute ``json`` holds ``frame.metadata`` (all run
parameters, nested) as a JSON string; reading returns that dict unchanged.
The file is built in memory and then written to a temporary name and moved into place
(atomic): a full disk fails in one plain write, never inside the HDF5 library.
"""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path

import h5py
import numpy as np

from powderbed import __version__
from powderbed.atomic import write_bytes
from powderbed.io.errors import FormatError
from powderbed.io.frame import Box, ParticleFrame

NAME = "hdf5"
FORMAT_NAME = "powderbed.frame"
FORMAT_VERSION = 1
EXTENSIONS = (".h5", ".hdf5")
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

# dataset path -> (units, expected trailing shape, required)
_DATASETS = {
    "particles/positions": ("m", (3,), True),
    "particles/radii": ("m", (), True),
    "particles/ids": ("1", (), True),
    "particles/velocities": ("m/s", (3,), False),
    "particles/angular_velocities": ("rad/s", (3,), False),
    "box/lo": ("m", None, True),
    "box/hi": ("m", None, True),
    "box/periodic": ("1", None, True),
    "time": ("s", None, True),
}


def sniff(head: bytes) -> bool:
    """True if the first bytes are the HDF5 signature."""
    return head.startswith(HDF5_SIGNATURE)


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (Path, os.PathLike)):
        return str(value)
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    raise TypeError(f"metadata value of type {type(value).__name__} is not JSON-serialisable: {value!r}")


def metadata_to_json(metadata: dict) -> str:
    """Serialise frame metadata (NumPy values become lists / Python scalars, paths strings)."""
    try:
        return json.dumps(metadata, default=_json_default, sort_keys=True)
    except TypeError as exc:
        raise ValueError(f"cannot store frame.metadata in HDF5: {exc}") from None


def write(frame: ParticleFrame, path: str | os.PathLike) -> None:
    """Write ``frame`` to ``path`` in the layout above, atomically (centres outside an open box are kept)."""
    frame.validate(within_box=False)
    document = metadata_to_json(frame.metadata)
    image = io.BytesIO()
    with h5py.File(image, "w") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["powderbed_version"] = __version__
        f.attrs["n_particles"] = len(frame)
        seed = frame.metadata.get("seed")
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            f.attrs["seed"] = int(seed)
        values = {
            "particles/positions": frame.positions,
            "particles/radii": frame.radii,
            "particles/ids": frame.ids,
            "particles/velocities": frame.velocities,
            "particles/angular_velocities": frame.angular_velocities,
            "box/lo": frame.box.lo,
            "box/hi": frame.box.hi,
            "box/periodic": frame.box.periodic,
            "time": np.float64(frame.time),
        }
        for name, value in values.items():
            if value is None:
                continue
            dataset = f.create_dataset(name, data=value)
            dataset.attrs["units"] = _DATASETS[name][0]
        f.create_group("metadata").attrs["json"] = document
    write_bytes(path, lambda handle: handle.write(image.getbuffer()))


def _dataset(f: h5py.File, path: str | os.PathLike, name: str, n: int | None) -> np.ndarray | None:
    units, trailing, required = _DATASETS[name]
    if name not in f:
        if required:
            raise FormatError(path, f"dataset /{name} is missing (not a complete powderbed HDF5 frame)")
        return None
    dataset = f[name]
    found = dataset.attrs.get("units")
    if isinstance(found, bytes):
        found = found.decode()
    if found != units:
        raise FormatError(path, f"dataset /{name} has units {found!r}, expected {units!r}")
    value = dataset[()]
    if trailing is not None and n is not None and value.shape != (n, *trailing):
        raise FormatError(path, f"dataset /{name} has shape {value.shape}, expected {(n, *trailing)}")
    return value


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None) -> ParticleFrame:
    """Read a powderbed HDF5 frame.

    Args:
        path: the ``.h5`` file.
        units: must be None or 'm' (the file declares its own units).
        box: optional Box (SI) replacing the stored one.
        timestep: must be None or 0 (one frame per file).

    Raises:
        FormatError: not a powderbed frame, a missing dataset, wrong units or shapes, or invalid values.
    """
    if units not in (None, "m", 1, 1.0):
        raise ValueError(f"{path}: a powderbed HDF5 file declares its units (SI); do not pass units={units!r}")
    if timestep not in (None, 0):
        raise ValueError(f"{path}: a powderbed HDF5 file holds one frame; timestep must be None or 0, got {timestep}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise FormatError(path, f"cannot open as HDF5 ({exc})") from None
    with f:
        kind = f.attrs.get("format")
        if isinstance(kind, bytes):
            kind = kind.decode()
        if kind != FORMAT_NAME:
            raise FormatError(path, f"HDF5 file is not a powderbed frame (root attribute format={kind!r})")
        version = int(f.attrs.get("format_version", -1))
        if version > FORMAT_VERSION:
            raise FormatError(path, f"format_version {version} is newer than this powderbed ({FORMAT_VERSION}); upgrade")
        positions = _dataset(f, path, "particles/positions", None)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise FormatError(path, f"dataset /particles/positions has shape {positions.shape}, expected (N, 3)")
        n = positions.shape[0]
        radii = _dataset(f, path, "particles/radii", n)
        ids = _dataset(f, path, "particles/ids", n)
        velocities = _dataset(f, path, "particles/velocities", n)
        angular = _dataset(f, path, "particles/angular_velocities", n)
        lo = _dataset(f, path, "box/lo", None)
        hi = _dataset(f, path, "box/hi", None)
        periodic = _dataset(f, path, "box/periodic", None)
        time = float(_dataset(f, path, "time", None))
        if "metadata" not in f or "json" not in f["metadata"].attrs:
            raise FormatError(path, "group /metadata with attribute 'json' is missing")
        try:
            metadata = json.loads(f["metadata"].attrs["json"])
        except json.JSONDecodeError as exc:
            raise FormatError(path, f"/metadata json attribute is not valid JSON ({exc})") from None
    try:
        stored_box = Box(lo, hi, periodic)
        frame = ParticleFrame(
            positions, radii, box if box is not None else stored_box, ids=ids, velocities=velocities,
            angular_velocities=angular, time=time, metadata=metadata,
        )
        frame.validate()
    except ValueError as exc:
        raise FormatError(path, str(exc)) from None
    if math.isinf(time):
        raise FormatError(path, f"/time is {time}, expected seconds (NaN for unknown)")
    return frame
