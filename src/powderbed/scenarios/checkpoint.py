"""Checkpoint files: a nested state (dicts, lists, arrays, scalars, strings) in one HDF5 file, written atomically.

Layout: each dict is an HDF5 group; arrays are datasets stored bit-exactly; Python scalars
and strings are attributes of their group (``None`` is recorded in the ``__none__``
attribute); reserved attributes start with ``__``, the root's ``__format__`` and
``__format_version__`` identify the file; lists and tuples become groups with attribute ``__sequence__`` holding their
length and items named ``0, 1, ...``.  Reading returns the same nested structure
(tuples come back as lists, NumPy scalars as Python scalars).
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from powderbed.atomic import write_bytes

FORMAT_NAME = "powderbed.checkpoint"
FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint file is missing, unreadable or not a powderbed checkpoint."""


def _write_node(group: h5py.Group, value: dict | list | tuple) -> None:
    items = value.items() if isinstance(value, dict) else ((str(k), v) for k, v in enumerate(value))
    if not isinstance(value, dict):
        group.attrs["__sequence__"] = len(value)
    nones = []
    for key, item in items:
        key = str(key)
        if "/" in key or key.startswith("__"):
            raise ValueError(f"checkpoint key {key!r} may not contain '/' or start with '__'")
        if isinstance(item, (dict, list, tuple)):
            _write_node(group.create_group(key), item)
        elif isinstance(item, np.ndarray):
            group.create_dataset(key, data=item)
        elif item is None:
            nones.append(key)
        elif isinstance(item, (bool, np.bool_)):
            group.attrs[key] = np.bool_(item)
        elif isinstance(item, (int, float, str, np.integer, np.floating)):
            group.attrs[key] = item
        else:
            raise TypeError(f"cannot store checkpoint entry {key!r} of type {type(item).__name__}")
    if nones:
        group.attrs["__none__"] = json.dumps(nones)


def _scalar(value: Any) -> Any:
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode()
    return value


def _read_node(group: h5py.Group) -> dict | list:
    out: dict[str, Any] = {}
    for key, attr in group.attrs.items():
        if not key.startswith("__"):
            out[key] = _scalar(attr)
    for key in json.loads(group.attrs.get("__none__", "[]")):
        out[key] = None
    for key, item in group.items():
        out[key] = _read_node(item) if isinstance(item, h5py.Group) else item[()]
    if "__sequence__" in group.attrs:
        return [out[str(i)] for i in range(int(group.attrs["__sequence__"]))]
    return out


def write_checkpoint(path: str | os.PathLike, state: dict) -> Path:
    """Write ``state`` (nested dict) to ``path`` atomically: a reader sees the old file or the new one.

    The file is built in memory first, so a full disk fails in one plain write (DiskFullError
    naming ``path``) and leaves the previous checkpoint and no temporary file behind.
    """
    path = Path(path)
    image = io.BytesIO()
    with h5py.File(image, "w") as f:
        f.attrs["__format__"] = FORMAT_NAME
        f.attrs["__format_version__"] = FORMAT_VERSION
        _write_node(f, state)
    return write_bytes(path, lambda handle: handle.write(image.getbuffer()))


def read_checkpoint(path: str | os.PathLike) -> dict:
    """The nested state dict stored by :func:`write_checkpoint`."""
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("__format__") != FORMAT_NAME:
                raise CheckpointError(f"{path} is not a powderbed checkpoint")
            if int(f.attrs.get("__format_version__", -1)) != FORMAT_VERSION:
                raise CheckpointError(f"{path}: checkpoint format version {f.attrs.get('__format_version__')} "
                                      f"is not supported (expected {FORMAT_VERSION})")
            return _read_node(f)
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc}") from None
