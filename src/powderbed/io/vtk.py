"""VTK files for ParaView: written with pyevtk (XML VTK, binary appended data), read with meshio.

- particles: unstructured grid of vertices (``.vtu``) with point data ``radius``, ``diameter``
  (m), ``id``, ``velocity`` (m/s), ``angular_velocity`` (rad/s); times live in the ``.pvd``
  (pyevtk places field data inside the Piece, where VTK readers ignore it, so none is written).
  In ParaView: Glyph filter, glyph type Sphere, scale array ``diameter``, scale factor 1.
- a snapshot series: ``NAME_000000.vtu`` ... plus ``NAME.pvd``, rebuilt atomically from the files
  present each time a snapshot is added, so a resumed run neither duplicates nor loses entries.
- the free-surface height map z_s(x, y) as image data (``.vti``), point data ``height`` (m).
- the Q_k Delaunay-triangle field as an unstructured grid of triangles (``.vtu``) with cell data,
  from shared vertices (``write_triangle_field``) or per-triangle vertices (``write_triangles``).

Reading (``read``, ``iter_frames``): spheres from any VTK file meshio reads (XML ``.vtu`` in
any encoding ParaView or pyevtk writes, legacy ``.vtk`` as LIGGGHTS' ``dump custom/vtk`` writes
it): the points are the centres, a point-data array gives the radius or the diameter, and id,
velocity and angular velocity are taken when present (names in ``POINT_DATA_NAMES``). A ``.pvd``
collection reads as a series of frames with the collection's times. VTK stores no box: pass one
(``box=``, CLI ``--box``), else the frame gets the bounding box of the spheres.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from pyevtk.hl import imageToVTK, pointsToVTK, unstructuredGridToVTK
from pyevtk.vtk import VtkGroup, VtkTriangle

from powderbed.atomic import atomic_path
from powderbed.io._text import assemble_frame, select_frame
from powderbed.io.errors import FormatError
from powderbed.io.frame import Box, ParticleFrame
from powderbed.io.units import length_scale

NAME = "vtk"
EXTENSIONS = (".vtu", ".vtk", ".pvd")

#: point-data names recognised when reading (first match wins), per quantity
POINT_DATA_NAMES = {
    "radius": ("radius", "Radius", "RADIUS", "r", "rad"),
    "diameter": ("diameter", "Diameter", "DIAMETER", "d", "dia"),
    "id": ("id", "ID", "Id", "ids"),
    "velocity": ("velocity", "Velocity", "v", "vel", "V"),
    "angular_velocity": ("angular_velocity", "AngularVelocity", "omega", "Omega", "angvel", "w"),
}


def sniff(head: bytes) -> bool:
    """An XML VTK file (``<VTKFile``: .vtu, .pvd, ...) or a legacy one (``# vtk DataFile``)."""
    return head.lstrip().startswith(b"# vtk DataFile") or b"<VTKFile" in head[:1024]


def _point_array(path: Path, data: dict, quantity: str, components: int) -> np.ndarray | None:
    for name in POINT_DATA_NAMES[quantity]:
        if name in data:
            values = np.asarray(data[name])
            values = values.reshape(len(values), -1)
            if values.shape[1] != components:
                raise FormatError(path, f"point data {name!r} has {values.shape[1]} components, expected "
                                        f"{components} for the {quantity.replace('_', ' ')}")
            return values[:, 0] if components == 1 else values
    return None


def _legacy_polydata(path: Path) -> tuple[np.ndarray, dict]:
    """Points and point data of a legacy POLYDATA file, with VTK (meshio reads no legacy POLYDATA)."""
    try:
        import vtk
        from vtk.util.numpy_support import vtk_to_numpy
    except ImportError:
        raise FormatError(path, "legacy VTK POLYDATA (as LIGGGHTS' dump custom/vtk writes) is read with the vtk "
                                "package: pip install vtk (or powderbed[vtk])") from None
    reader = vtk.vtkPolyDataReader()
    reader.SetFileName(str(path))
    reader.ReadAllScalarsOn()
    reader.ReadAllVectorsOn()
    reader.ReadAllFieldsOn()
    reader.Update()
    output = reader.GetOutput()
    if output.GetPoints() is None:
        raise FormatError(path, "cannot read it as VTK (legacy POLYDATA without points)")
    point_data = output.GetPointData()
    data = {point_data.GetArrayName(k): vtk_to_numpy(point_data.GetArray(k))
            for k in range(point_data.GetNumberOfArrays()) if point_data.GetArray(k) is not None}
    return vtk_to_numpy(output.GetPoints().GetData()), data


def _points_and_data(path: Path) -> tuple[np.ndarray, dict]:
    """(N, 3) points and point-data arrays of an XML UnstructuredGrid or a legacy VTK file."""
    import meshio.vtk
    import meshio.vtu  # imported here: only reading needs meshio

    with open(path, "rb") as f:
        head = f.read(1024)
    if b"<VTKFile" in head:
        kind = re.search(rb'type="(\w+)"', head)
        if kind is None or kind.group(1) != b"UnstructuredGrid":
            found = kind.group(1).decode() if kind else "unknown"
            raise FormatError(path, f"XML VTK of type {found!r}: only UnstructuredGrid (.vtu) files are read "
                                    f"(in ParaView: Save Data as .vtu, or legacy .vtk)")
        reader = meshio.vtu.read
    elif re.search(rb"DATASET\s+POLYDATA", head):
        return _legacy_polydata(path)
    else:
        reader = meshio.vtk.read
    try:
        mesh = reader(str(path))
    except Exception as exc:  # meshio raises ReadError, KeyError, ValueError ... for a bad file
        raise FormatError(path, f"cannot read it as VTK ({type(exc).__name__}: {exc})") from None
    return mesh.points, mesh.point_data


def _read_one(path: Path, units, box: Box | None, time: float, metadata: dict) -> ParticleFrame:
    points, data = _points_and_data(path)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise FormatError(path, f"points have shape {points.shape}, expected (N, 3) sphere centres")
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if bad.size:
        raise FormatError(path, f"point {int(bad[0])} is at {points[bad[0]].tolist()}: positions must be finite")
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}
    radius = _point_array(path, data, "radius", 1)
    diameter = _point_array(path, data, "diameter", 1) if radius is None else None
    if radius is None and diameter is None:
        raise FormatError(path, "no point data with the radius or diameter (names tried: "
                                f"{', '.join(POINT_DATA_NAMES['radius'] + POINT_DATA_NAMES['diameter'])}; "
                                f"the file has: {', '.join(data) or 'none'})")
    size, size_name = (radius, "radius") if radius is not None else (diameter, "diameter")
    size = np.asarray(size, dtype=np.float64)
    bad = np.flatnonzero(~(size > 0))
    if bad.size:
        raise FormatError(path, f"{size_name} of point {int(bad[0])} is {float(size[bad[0]])!r}; it must be > 0")
    columns[size_name] = size
    for quantity, names in (("velocity", ("vx", "vy", "vz")), ("angular_velocity", ("omegax", "omegay", "omegaz"))):
        vector = _point_array(path, data, quantity, 3)
        if vector is not None:
            columns.update({name: np.asarray(vector[:, k], dtype=np.float64) for k, name in enumerate(names)})
    ids = _point_array(path, data, "id", 1)
    if ids is not None:
        if not np.issubdtype(ids.dtype, np.integer):
            whole = np.isfinite(ids) & (ids == np.round(ids))
            if not whole.all():
                k = int(np.flatnonzero(~whole)[0])
                raise FormatError(path, f"id of point {k} is {ids[k]!r}, not a whole number")
        ids = ids.astype(np.int64)
        order = np.argsort(ids, kind="stable")
        repeated = np.flatnonzero(ids[order][1:] == ids[order][:-1])
        if repeated.size:
            raise FormatError(path, f"id {ids[order][repeated[0]]} appears twice (points "
                                    f"{int(order[repeated[0]])} and {int(order[repeated[0] + 1])})")
        columns["id"] = ids
    return assemble_frame(path, columns, np.arange(1, len(points) + 1), length_scale(units), box, None, time,
                          metadata)


def _is_collection(path: Path) -> bool:
    with open(path, "rb") as f:
        return b'type="Collection"' in f.read(1024)


def _frames(path: Path, units, box: Box | None) -> Iterator[ParticleFrame]:
    source = {"format": NAME, "path": str(path), "units": units or "m"}
    if not _is_collection(path):
        yield _read_one(path, units, box, math.nan, {"source": {**source, "frame": 0}})
        return
    try:
        entries = read_pvd(path)
    except ElementTree.ParseError as exc:
        raise FormatError(path, f"not a valid ParaView collection: {exc}") from None
    for index, (time, file) in enumerate(entries):
        member = path.parent / file
        if not member.exists():
            raise FormatError(path, f"dataset {index} ({file}) does not exist")
        yield _read_one(member, units, box, time, {"source": {**source, "frame": index, "file": str(member)}})


def iter_frames(path: str | os.PathLike, units=None, box: Box | None = None) -> Iterator[ParticleFrame]:
    """Yield the frame of a VTK file, or every frame of a ``.pvd`` collection, in SI units."""
    yield from _frames(Path(path), units, box)


def read(path: str | os.PathLike, units=None, box: Box | None = None, timestep: int | None = None) -> ParticleFrame:
    """Read a VTK file's spheres, or frame number ``timestep`` (0-based; None: the last) of a
    ``.pvd`` collection, in SI units."""
    return select_frame(path, _frames(Path(path), units, box), timestep,
                        key=lambda index, frame: index, key_name="frame index")


def _columns(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.ascontiguousarray(values[:, k], dtype=np.float64) for k in range(3))


def _write_vtk(path: Path, suffix: str, writer, *args, **kwargs) -> Path:
    """Run a pyevtk writer (which appends ``suffix`` itself) into a temporary name, then replace ``path``."""
    if path.suffix != suffix:
        raise ValueError(f"{path}: expected a file name ending in {suffix}")
    with atomic_path(path) as temporary:
        written = temporary.with_suffix(suffix)  # pyevtk appends the suffix to the name it is given
        try:
            writer(str(temporary.with_suffix("")), *args, **kwargs)
            os.replace(written, temporary)
        finally:
            written.unlink(missing_ok=True)
    return path


def write(frame: ParticleFrame, path: str | os.PathLike) -> Path:
    """Write the spheres of ``frame`` as a ``.vtu`` point cloud (SI units), atomically."""
    frame.validate(within_box=False)
    data = {
        "radius": frame.radii.copy(),
        "diameter": 2.0 * frame.radii,
        "id": frame.ids.copy(),
    }
    if frame.velocities is not None:
        data["velocity"] = _columns(frame.velocities)
    if frame.angular_velocities is not None:
        data["angular_velocity"] = _columns(frame.angular_velocities)
    x, y, z = _columns(frame.positions)
    return _write_vtk(Path(path), ".vtu", pointsToVTK, x, y, z, data=data)


def read_pvd(path: str | os.PathLike) -> list[tuple[float, str]]:
    """The (time, file relative to the .pvd) entries of a ParaView collection, in file order."""
    root = ElementTree.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


def write_pvd(path: str | os.PathLike, entries: list[tuple[float, str | os.PathLike]]) -> Path:
    """Write a ParaView ``.pvd`` collection of (time s, file) entries, atomically.

    Files are stored relative to the ``.pvd``'s directory.
    """
    path = Path(path)
    if path.suffix != ".pvd":
        raise ValueError(f"{path}: a ParaView collection must end in .pvd")
    with atomic_path(path) as temporary:
        written = temporary.with_suffix(".pvd")  # VtkGroup appends .pvd to the name it is given
        try:
            group = VtkGroup(str(temporary.with_suffix("")))
            for time, file in entries:
                group.addFile(str(path.parent / file), sim_time=time)
            group.save()
            os.replace(written, temporary)
        finally:
            written.unlink(missing_ok=True)
    return path


class ParticleSeries:
    """A snapshot series ``DIRECTORY/NAME_<index>.vtu`` with its ``DIRECTORY/NAME.pvd``.

    Re-adding an index (a resumed run repeating a snapshot) replaces that snapshot; the
    collection always lists each existing snapshot once, ordered by time.
    """

    def __init__(self, directory: str | os.PathLike, name: str = "particles") -> None:
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise ValueError(f"series name {name!r} must be a plain file-name stem (letters, digits, _ . -)")
        self.directory = Path(directory)
        self.name = name
        self.pvd_path = self.directory / f"{name}.pvd"
        self._pattern = re.compile(rf"{re.escape(name)}_(\d{{6}})\.vtu")

    def snapshot_path(self, index: int) -> Path:
        """File of snapshot ``index`` (0 <= index < 1e6)."""
        if not 0 <= index < 1_000_000:
            raise ValueError(f"snapshot index must be in [0, 999999], got {index}")
        return self.directory / f"{self.name}_{index:06d}.vtu"

    def entries(self) -> list[tuple[float, str]]:
        """(time s, file name) of the snapshots listed in the collection whose files exist."""
        if not self.pvd_path.exists():
            return []
        return [(t, f) for t, f in read_pvd(self.pvd_path) if (self.directory / f).exists()]

    def add(self, frame: ParticleFrame, index: int | None = None) -> Path:
        """Write ``frame`` as snapshot ``index`` (None: one past the highest listed) and rebuild the collection."""
        listed = dict((f, t) for t, f in self.entries())
        if index is None:
            indices = [int(m.group(1)) for f in listed if (m := self._pattern.fullmatch(f))]
            index = max(indices, default=-1) + 1
        path = write(frame, self.snapshot_path(index))
        listed[path.name] = frame.time if math.isfinite(frame.time) else float(index)
        ordered = sorted(((t, f) for f, t in listed.items()), key=lambda entry: (entry[0], entry[1]))
        write_pvd(self.pvd_path, ordered)
        return path


def write_height_map(
    path: str | os.PathLike,
    height: np.ndarray,
    origin: tuple[float, float],
    spacing: tuple[float, float],
) -> Path:
    """Write the digitised free surface z_s as VTK image data (``.vti``).

    Args:
        path: output file ending in ``.vti``.
        height: (nx, ny) z_s in m, indexed ``height[i_x, i_y]`` at (x0 + i_x dx, y0 + i_y dy).
        origin: (x0, y0) of the first grid point (m).
        spacing: (dx, dy) grid spacing (m).

    For an analysis ``HeightMap`` ``hm`` (points at cell centres):
    ``write_height_map(path, hm.z, (hm.x[0], hm.y[0]), (hm.dx, hm.dy))``.
    """
    height = np.asarray(height, dtype=np.float64)
    if height.ndim != 2:
        raise ValueError(f"height map must be a 2-D (nx, ny) array, got shape {height.shape}")
    if not all(s > 0 for s in spacing):
        raise ValueError(f"height map spacing must be positive, got {spacing}")
    point_data = {"height": np.asfortranarray(height[:, :, np.newaxis])}
    return _write_vtk(
        Path(path), ".vti", imageToVTK,
        origin=(float(origin[0]), float(origin[1]), 0.0),
        spacing=(float(spacing[0]), float(spacing[1]), 1.0),
        pointData=point_data,
    )


def write_triangle_field(
    path: str | os.PathLike,
    points: np.ndarray,
    triangles: np.ndarray,
    cell_data: dict[str, np.ndarray],
) -> Path:
    """Write a triangulation with per-triangle values (e.g. Q_k, Q'_k, Lambda_k) as a ``.vtu``.

    Args:
        path: output file ending in ``.vtu``.
        points: (P, 2) projected particle centres (m), or (P, 3).
        triangles: (T, 3) vertex indices into ``points``.
        cell_data: name -> (T,) values, one per triangle.
    """
    points = np.asarray(points, dtype=np.float64)
    triangles = np.asarray(triangles)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (P, 2) or (P, 3), got {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3:
        raise ValueError(f"triangles must have shape (T, 3), got {triangles.shape}")
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(points)):
        raise ValueError(f"triangle vertex indices must lie in [0, {len(points) - 1}]")
    n_triangles = len(triangles)
    cells = {}
    for name, values in cell_data.items():
        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.shape != (n_triangles,):
            raise ValueError(f"cell data {name!r} must have shape ({n_triangles},), got {values.shape}")
        cells[name] = values
    x = np.ascontiguousarray(points[:, 0])
    y = np.ascontiguousarray(points[:, 1])
    z = np.ascontiguousarray(points[:, 2]) if points.shape[1] == 3 else np.zeros(len(points))
    return _write_vtk(
        Path(path), ".vtu", unstructuredGridToVTK, x, y, z,
        connectivity=np.ascontiguousarray(triangles.ravel(), dtype=np.int64),
        offsets=np.arange(3, 3 * n_triangles + 1, 3, dtype=np.int64),
        cell_types=np.full(n_triangles, VtkTriangle.tid, dtype=np.uint8),
        cellData=cells,
    )


def write_triangles(path: str | os.PathLike, vertices: np.ndarray, cell_data: dict[str, np.ndarray]) -> Path:
    """Write triangles given by their own vertex coordinates, with per-triangle values, as a ``.vtu``.

    For periodic tessellations whose triangles are unwrapped across the y boundary (e.g.
    ``Tessellation.vertices``), where shared vertex indices would draw triangles across the box.

    Args:
        path: output file ending in ``.vtu``.
        vertices: (T, 3, 2) or (T, 3, 3) vertex coordinates of each triangle (m).
        cell_data: name -> (T,) values, one per triangle.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[1] != 3 or vertices.shape[2] not in (2, 3):
        raise ValueError(f"vertices must have shape (T, 3, 2) or (T, 3, 3), got {vertices.shape}")
    points = vertices.reshape(-1, vertices.shape[2])
    return write_triangle_field(path, points, np.arange(len(points)).reshape(-1, 3), cell_data)
