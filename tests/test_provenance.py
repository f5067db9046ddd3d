"""The provenance recorded with every output: versions, source commit, machine."""

import subprocess
from pathlib import Path

import numpy as np
import pytest

import powderbed
from powderbed import provenance as prov


def test_versions_and_machine_are_those_of_this_process():
    p = prov.provenance()
    assert p["powderbed_version"] == powderbed.__version__
    assert p["libraries"]["numpy"] == np.__version__
    assert set(p["libraries"]) == set(prov.LIBRARIES)
    assert p["cpu_count"] >= 1 and p["python"].count(".") == 2


def test_commit_is_the_checkout_head_when_imported_from_git():
    source = Path(prov.__file__).resolve().parent
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("powderbed is not imported from a git checkout here")
    info = prov.source_commit()
    assert info["commit"] == head.stdout.strip() and isinstance(info["dirty"], bool)


def test_without_git_the_commit_is_unknown_not_an_error(monkeypatch):
    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")
    monkeypatch.setattr(prov.subprocess, "run", no_git)
    assert prov.source_commit() == {"commit": None, "dirty": None}
