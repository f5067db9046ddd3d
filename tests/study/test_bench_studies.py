"""Every study file the benchmarks and docs cite (bench/studies/, the worked example) is valid and names its command.

These files are run only by hand, for hours; a key renamed in the config would otherwise surface only then.
"""

from pathlib import Path

import pytest

from powderbed.study.config import load_study

ROOT = Path(__file__).resolve().parents[2]
STUDIES = sorted((ROOT / "bench" / "studies").rglob("*.toml"))


def test_there_are_study_files_to_check():
    assert len(STUDIES) >= 10


@pytest.mark.parametrize("path", STUDIES + [ROOT / "examples" / "medium_study" / "study.toml"],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_a_cited_study_file_loads_into_layers(path):
    plan = load_study(path)
    assert len(plan.layers) >= 1


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_bench_study_file_names_the_command_that_runs_it(path):
    """Its header says `powderbed study <its own path> -o ...`, so a result can be traced to the file."""
    assert f"powderbed study {path.relative_to(ROOT)} -o " in path.read_text()
