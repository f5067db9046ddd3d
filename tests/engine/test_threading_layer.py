"""The threading layer: TBB preferred when its wheel is installed, and the layer never changes a result."""

import json
import os
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version

import numba
import numpy as np
import pytest

from powderbed import provenance as prov
from powderbed import threading_layer

try:
    version("tbb")
    HAVE_TBB = True
except PackageNotFoundError:
    HAVE_TBB = False

#: a small pour on 2 threads, its final state written as JSON (layer, positions, velocities)
SCRIPT = """
import json, sys
sys.path.insert(0, {tests!r})
from engine.test_simulation import small_pour
import numba
sim = small_pour(threads=2)
sim.step(300)
print(json.dumps({{"layer": numba.threading_layer(), "positions": sim.positions.tolist(),
                   "velocities": sim.velocities.tolist(), "rebuilds": sim.rebuild_count}}))
"""


def _run_on(layer: str | None) -> dict:
    env = dict(os.environ)
    env.pop("NUMBA_THREADING_LAYER", None)
    if layer:
        env["NUMBA_THREADING_LAYER"] = layer
    env["NUMBA_NUM_THREADS"] = "2"
    tests = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run([sys.executable, "-c", SCRIPT.format(tests=tests)], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not HAVE_TBB, reason="the tbb wheel is not installed")
def test_tbb_is_preferred_and_gives_the_libgomp_trajectory_to_the_bit():
    default = _run_on(None)
    omp = _run_on("omp")
    assert default["layer"] == "tbb" and omp["layer"] == "omp"
    assert default["rebuilds"] == omp["rebuilds"] > 2
    np.testing.assert_array_equal(np.array(default["positions"]), np.array(omp["positions"]))
    np.testing.assert_array_equal(np.array(default["velocities"]), np.array(omp["velocities"]))


def test_a_layer_chosen_by_the_user_is_left_alone(monkeypatch):
    monkeypatch.setenv("NUMBA_THREADING_LAYER", "omp")
    monkeypatch.setattr(numba.config, "THREADING_LAYER_PRIORITY", ["x"])
    assert threading_layer.configure() == []
    assert numba.config.THREADING_LAYER_PRIORITY == ["x"]


def test_without_the_tbb_wheel_libgomp_comes_first(monkeypatch):
    monkeypatch.delenv("NUMBA_THREADING_LAYER", raising=False)
    monkeypatch.setattr(threading_layer, "load_tbb_runtime", lambda: None)
    monkeypatch.setattr(numba.config, "THREADING_LAYER_PRIORITY", list(numba.config.THREADING_LAYER_PRIORITY))
    assert threading_layer.configure() == ["omp", "tbb", "workqueue"]


def test_the_provenance_records_the_layer_that_ran():
    from test_simulation import small_pour

    small_pour(threads=1).step(2)
    assert prov.provenance()["threading_layer"] == numba.threading_layer()
