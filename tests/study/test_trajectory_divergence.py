"""bench/trajectory_divergence.py: two versions' states compared particle by particle, by id."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from trajectory_divergence import compare  # noqa: E402


def _state(ids, x, w, rebuilds, n=10):
    return {f"ids_{n}": np.asarray(ids), f"x_{n}": np.asarray(x, float), f"w_{n}": np.asarray(w, float),
            f"rebuilds_{n}": np.array(rebuilds)}


def test_states_are_matched_by_id_and_a_particle_only_one_version_removed_is_left_out():
    x = np.arange(12.0).reshape(4, 3)
    w = np.ones((4, 3))
    a = _state([0, 1, 2, 3], x, w, 2)
    moved = x[[0, 1, 3]].copy()
    moved[2, 1] += 1e-15  # id 3 moved by 1e-15 m in the other version; id 2 removed there
    spun = w[[0, 1, 3]].copy()
    spun[0, 0] = 1.5
    b = _state([0, 1, 3], moved, spun, 3)
    (r,) = compare(a, b, [10])
    assert r["max_dx_m"] == pytest.approx(1e-15, rel=1e-3)
    assert r["max_dw_rel"] == pytest.approx(0.5)
    assert r["rebuilds"] == [2, 3] and r["particles"] == [4, 3]


def test_identical_states_give_zero():
    x = np.random.default_rng(1).random((5, 3))
    a = _state([4, 3, 2, 1, 0], x, x, 1)
    (r,) = compare(a, dict(a), [10])
    assert r["max_dx_m"] == 0.0 and r["max_dw_rel"] == 0.0


def test_a_thread_count_below_one_is_refused(tmp_path, capsys):
    from trajectory_divergence import main

    with pytest.raises(SystemExit):
        main([str(tmp_path), "--other", str(tmp_path), "--threads", "0"])
    assert "--threads 0 must be at least 1" in capsys.readouterr().err
