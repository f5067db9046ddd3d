"""Property-based: random valid files parse exactly; random corruptions always raise FormatError."""

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from powderbed.io import Box, FormatError, ParticleFrame, read_frame, write_frame

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
BOX_HI = np.array([1e-3, 5e-4, 4e-4])

coordinate = st.floats(0.0, 1.0, allow_nan=False, allow_infinity=False)
radius = st.floats(1e-7, 1e-4, allow_nan=False, exclude_min=False)
speed = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@st.composite
def particle_tables(draw):
    """n particles as canonical columns (SI) plus a random column order for the file."""
    n = draw(st.integers(1, 12))
    columns = {
        "id": np.array(draw(st.lists(st.integers(1, 10**9), min_size=n, max_size=n, unique=True)), dtype=float),
        "radius": np.array(draw(st.lists(radius, min_size=n, max_size=n))),
    }
    for k, axis in enumerate("xyz"):
        columns[axis] = np.array(draw(st.lists(coordinate, min_size=n, max_size=n))) * BOX_HI[k]
    if draw(st.booleans()):
        for name in ("vx", "vy", "vz"):
            columns[name] = np.array(draw(st.lists(speed, min_size=n, max_size=n)))
    order = draw(st.permutations(list(columns)))
    return columns, order


def _expect_exact(frame, columns):
    np.testing.assert_array_equal(frame.positions, np.column_stack([columns[a] for a in "xyz"]))
    np.testing.assert_array_equal(frame.radii, columns["radius"])
    np.testing.assert_array_equal(frame.ids, columns["id"].astype(np.int64))
    if "vx" in columns:
        np.testing.assert_array_equal(frame.velocities, np.column_stack([columns[v] for v in ("vx", "vy", "vz")]))
    else:
        assert frame.velocities is None


def _text_rows(columns, order, separator):
    n = len(columns["radius"])
    rows = []
    for i in range(n):
        rows.append(separator.join(str(int(columns[c][i])) if c == "id" else repr(float(columns[c][i])) for c in order))
    return rows


@SETTINGS
@given(table=particle_tables(), extra=st.booleans(), scaled=st.booleans())
def test_random_lammps_dumps_in_any_column_order_parse_exactly(table, extra, scaled):
    columns, order = table
    names = list(order)
    file_columns = dict(columns)
    if scaled:  # xs = x / L with lo = 0, read back as lo + xs L
        for k, axis in enumerate("xyz"):
            file_columns[axis] = columns[axis] / BOX_HI[k]
            columns = {**columns, axis: 0.0 + file_columns[axis] * BOX_HI[k]}
        names = [f"{c}s" if c in "xyz" else c for c in names]
    if extra:
        names.append("type")
        file_columns["type"] = np.ones(len(columns["radius"]))
        order = list(order) + ["type"]
    n = len(columns["radius"])
    header = ["ITEM: TIMESTEP", "7", "ITEM: NUMBER OF ATOMS", str(n), "ITEM: BOX BOUNDS ff pp ff",
              *(f"0 {hi!r}" for hi in BOX_HI.tolist()), "ITEM: ATOMS " + " ".join(names)]
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "random.dump"
        path.write_text("\n".join(header + _text_rows(file_columns, order, " ")) + "\n")
        _expect_exact(read_frame(path), columns)


ALIASES = {"x": ["x", "X", "pos_x", "x [m]"], "y": ["y", "position_y"], "z": ["z", "Z (m)"],
           "radius": ["radius", "r", "R", "rad"], "id": ["id", "particle_id"], "vx": ["vx", "v_x"],
           "vy": ["vy", "vel_y"], "vz": ["vz", "velocity_z"]}


@SETTINGS
@given(table=particle_tables(), separator=st.sampled_from([",", " ", "\t", ";", " , "]), data=st.data())
def test_random_tables_with_any_header_aliases_parse_exactly(table, separator, data):
    columns, order = table
    header = [data.draw(st.sampled_from(ALIASES[c])) for c in order]
    joiner = separator.strip() or separator
    if joiner in (" ", "\t"):
        header = [h.replace(" ", "") for h in header]  # whitespace tables cannot hold spaced names
    text = joiner.join(header) + "\n" + "\n".join(_text_rows(columns, order, separator)) + "\n"
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "random.csv"
        path.write_text(text)
        _expect_exact(read_frame(path, format="table"), columns)


def _layer(n: int, seed: int) -> ParticleFrame:
    rng = np.random.default_rng(seed)
    return ParticleFrame(rng.uniform(0, 1, (n, 3)) * BOX_HI, rng.uniform(1e-6, 3e-5, n),
                         Box([0, 0, 0], BOX_HI, [False, True, False]), ids=np.arange(1, n + 1),
                         velocities=rng.normal(0, 1e-2, (n, 3)), time=0.5)


# format file name -> (index of the first data line, index of the radius field, field separator)
WRITTEN = {"layer.dump": (13, 5, None), "layer.data": (1, 6, None), "layer.xyz": (2, 5, None),
           "layer.csv": (1, 4, ","), "layer.yade": (1, 3, "\t")}
COUNTED = {"layer.dump", "layer.data", "layer.xyz"}  # formats that state how many particles follow
JUNK = ["abc", "nan", "inf", "-inf", "1e999", "1..2", "--1", "0x1f", "", "1,2"]


@SETTINGS
@given(name=st.sampled_from(sorted(WRITTEN)), n=st.integers(1, 6), seed=st.integers(0, 1000),
       kind=st.sampled_from(["truncate", "junk", "drop-field", "add-field", "negative-radius", "drop-line", "repeat-line"]),
       data=st.data())
def test_random_corruptions_raise_format_error(name, n, seed, kind, data):
    if kind in ("drop-line", "repeat-line") and name not in COUNTED:
        name = "layer.dump"  # count-less tables cannot tell a missing row from a shorter table
    first, radius_field, separator = WRITTEN[name]
    with tempfile.TemporaryDirectory() as directory:
        path = write_frame(_layer(n, seed), Path(directory) / name)
        text = path.read_text()
        lines = text.split("\n")[:-1]
        row = data.draw(st.integers(first, len(lines) - 1))
        fields = lines[row].split(separator)
        # the species of XYZ and the type of LAMMPS are labels powderbed neither reads nor returns
        numeric = [k for k in range(len(fields)) if fields[k] != "P" and not (name == "layer.dump" and k == 1)]
        if kind == "truncate":
            cut = data.draw(st.integers(1, len(text) - 1).filter(lambda p: text[p - 1] != "\n"))
            text = text[:cut]
        else:
            if kind == "junk":
                fields[data.draw(st.sampled_from(numeric))] = data.draw(st.sampled_from(JUNK))
            elif kind == "drop-field":
                del fields[data.draw(st.sampled_from(numeric))]
            elif kind == "add-field":
                fields.insert(data.draw(st.integers(0, len(fields))), "1.0")
            elif kind == "negative-radius":
                fields[radius_field] = "-" + fields[radius_field]
            joined = (separator or " ").join(fields)
            if kind == "drop-line":
                del lines[row]
            elif kind == "repeat-line":
                lines.insert(row, lines[row])
            else:
                lines[row] = joined
            text = "\n".join(lines) + "\n"
        path.write_text(text)
        try:
            read_frame(path)
        except FormatError as error:
            assert error.path == str(path)
        else:
            raise AssertionError(f"{kind} corruption of {name} was read silently:\n{text}")


finite = st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-300, 1e300, allow_nan=False, allow_infinity=False)


@st.composite
def frames(draw):
    """Frames with arbitrary finite values (any magnitude, subnormals and -0.0 included); centres lie
    inside the box along its open axes, anywhere along periodic ones."""
    n = draw(st.integers(1, 8))
    vectors = st.lists(st.tuples(finite, finite, finite), min_size=n, max_size=n)
    lo, hi = [-1.0, -2.0, 0.0], [1.0, 2.0, 3.0]
    periodic = draw(st.lists(st.booleans(), min_size=3, max_size=3))
    axes = [finite if periodic[k] else st.floats(lo[k], hi[k]) for k in range(3)]
    centres = st.lists(st.tuples(*axes), min_size=n, max_size=n)
    return ParticleFrame(
        np.array(draw(centres)), np.array(draw(st.lists(positive, min_size=n, max_size=n))),
        Box(lo, hi, periodic),
        ids=np.array(draw(st.lists(st.integers(-2**62, 2**62), min_size=n, max_size=n, unique=True))),
        velocities=np.array(draw(vectors)), angular_velocities=np.array(draw(vectors)),
        time=draw(finite),
    )


@SETTINGS
@given(frame=frames(), name=st.sampled_from(["a.h5", "a.dump", "a.xyz", "a.data", "a.csv", "a.txt", "a.yade"]))
def test_any_finite_values_survive_every_text_and_binary_writer_exactly(frame, name):
    with tempfile.TemporaryDirectory() as directory:
        path = write_frame(frame, Path(directory) / name)
        back = read_frame(path, box=frame.box)
        if name in ("a.h5", "a.dump", "a.xyz"):
            stored = read_frame(path).box
            assert (stored.lo.tolist(), stored.hi.tolist(), stored.periodic.tolist()) == (
                frame.box.lo.tolist(), frame.box.hi.tolist(), frame.box.periodic.tolist())
    if name in ("a.h5", "a.dump", "a.xyz", "a.data"):
        assert back.time == frame.time
    np.testing.assert_array_equal(back.positions, frame.positions)
    np.testing.assert_array_equal(back.radii, frame.radii)
    if name not in ("a.data", "a.yade"):
        np.testing.assert_array_equal(back.ids, frame.ids)
    if name != "a.yade":
        np.testing.assert_array_equal(back.velocities, frame.velocities)
        np.testing.assert_array_equal(back.angular_velocities, frame.angular_velocities)
