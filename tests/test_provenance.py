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
    import llvmlite.binding as llvm
    import numba

    assert p["cpu_target"] == (numba.config.CPU_NAME or llvm.get_host_cpu_name()) and p["cpu_target"]


def test_the_cpu_target_is_the_one_numba_is_told_to_compile_for(monkeypatch):
    import numba

    monkeypatch.setattr(numba.config, "CPU_NAME", "skylake")
    assert prov._cpu_target() == "skylake"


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


def _git_log(*args: str) -> list[str]:
    source = Path(prov.__file__).resolve().parent
    done = subprocess.run(["git", "log", "--format=%H", *args], cwd=source, capture_output=True, text=True)
    return done.stdout.split() if done.returncode == 0 else []


def test_layer_code_changes_lists_the_engine_files_a_commit_touched():
    engine_commits = _git_log("-n", "1", "--", "engine/forces.py")
    if not engine_commits:
        pytest.skip("powderbed is not imported from a full git checkout here")
    commit = engine_commits[0]
    parents = _git_log("-n", "1", "--skip", "1", commit)
    if not parents:
        pytest.skip("the checkout is too shallow")
    assert "src/powderbed/engine/forces.py" in prov.layer_code_changes(parents[0], commit)
    assert prov.layer_code_changes(commit, commit) == []
    repose_commits = _git_log("-n", "1", "--", "scenarios/repose.py")
    repose_parent = _git_log("-n", "1", "--skip", "1", repose_commits[0]) if repose_commits else []
    if repose_parent:  # the repose scenario is not layer code
        assert "src/powderbed/scenarios/repose.py" not in prov.layer_code_changes(repose_parent[0], repose_commits[0])


def test_layer_code_changes_of_an_unknown_commit_is_unknown():
    assert prov.layer_code_changes("0" * 40, "1" * 40) is None


def test_a_resume_on_another_cpu_target_is_flagged_but_another_threading_layer_is_not(monkeypatch):
    from powderbed.scenarios import rundir

    now = prov.provenance()
    assert now["threading_layer"] in ("tbb", "omp", "workqueue")
    assert "provenance_at_finish" not in rundir._provenance_entries({"provenance": dict(now)})
    other_layer = dict(now, threading_layer="workqueue" if now["threading_layer"] != "workqueue" else "omp")
    assert "provenance_at_finish" not in rundir._provenance_entries({"provenance": other_layer})
    other_cpu = dict(now, cpu_target="skylake" if now["cpu_target"] != "skylake" else "znver4")
    assert rundir._provenance_entries({"provenance": other_cpu})["provenance_at_finish"] == now
