"""The committed worked example (examples/medium_study, issue 15) re-renders from its own tables."""

import csv
import math
import shutil
from pathlib import Path

from click.testing import CliRunner

from powderbed.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "medium_study"
TABLES = ("layers.csv", "strips.csv", "scatter.csv", "trends.csv")


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _same_table(a: Path, b: Path) -> bool:
    """The same header and cells; numbers equal to a relative 1e-9 (NaN equal to NaN)."""
    rows_a, rows_b = (list(csv.reader(p.open())) for p in (a, b))
    if len(rows_a) != len(rows_b) or rows_a[:1] != rows_b[:1]:
        return False
    for row_a, row_b in zip(rows_a, rows_b):
        if len(row_a) != len(row_b):
            return False
        for x, y in zip(row_a, row_b):
            u, v = _number(x), _number(y)
            if u is None or v is None:
                if x != y:
                    return False
            elif not (math.isclose(u, v, rel_tol=1e-9, abs_tol=1e-12) or (math.isnan(u) and math.isnan(v))):
                return False
    return True


def test_the_worked_example_holds_no_particle_file_and_stays_small():
    files = [p for p in EXAMPLE.rglob("*") if p.is_file()]
    assert (EXAMPLE / "study.json").is_file() and (EXAMPLE / "README.md").is_file()
    assert not [p for p in files if p.suffix in (".h5", ".vtu", ".pvd") or "snapshots" in p.parts]
    assert sum(p.stat().st_size for p in files) < 20e6


def test_the_worked_example_rerenders_the_same_tables_from_its_folder_alone(tmp_path):
    copy = tmp_path / "example"
    shutil.copytree(EXAMPLE, copy, ignore=shutil.ignore_patterns("report.html", "figures", *TABLES, "summary.md"))
    result = CliRunner().invoke(main, ["report", str(copy)])
    assert result.exit_code == 0, result.output
    for name in TABLES:  # numbers to round-off (other NumPy/SciPy versions may differ in the last digits)
        assert _same_table(copy / name, EXAMPLE / name), name
    assert (copy / "report.html").stat().st_size > 100_000
    assert len(list((copy / "figures").glob("*.png"))) == len(list((EXAMPLE / "figures").glob("*.png")))
