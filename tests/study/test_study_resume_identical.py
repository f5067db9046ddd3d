"""A study killed (SIGKILL) in the middle of a layer and rerun ends with the same numbers
as a study that was never interrupted (issue 17).

The layer is cohesive (gamma = 0.5 mJ/m^2), checkpoints come every 0.2 s of wall time, so
both studies write checkpoints at different, wall-clock-chosen steps; the killed one
resumes from its last checkpoint. layers.csv and strips.csv must be equal cell by cell,
except the wall-time, CPU-time and throughput columns, and the final particle files bit for bit.
"""

from __future__ import annotations

import csv
import signal
import subprocess
import time

import numpy as np

from powderbed.io import read_frame

from miniature_study import STUDY_COMMAND, miniature_study

STUDY = miniature_study("resume identical", (0.5,),
                        extra_overrides='"output.checkpoint_interval_wall_s" = 0.2\n')
TIMING = ("wall", "cpu", "steps_per_s")  # timing columns: particle_steps_per_s too


def _table(path):
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    return [{k: v for k, v in row.items() if not any(t in k for t in TIMING)} for row in rows]


def test_a_layer_killed_mid_run_and_resumed_gives_the_uninterrupted_results(tmp_path):
    study_file = tmp_path / "study.toml"
    study_file.write_text(STUDY)
    plain, killed_out = tmp_path / "plain", tmp_path / "killed"
    done = subprocess.run([*STUDY_COMMAND, str(study_file), "-o", str(plain), "--workers", "1"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr

    layer = killed_out / "layers" / "g0.5_s1"
    killed = subprocess.Popen([*STUDY_COMMAND, str(study_file), "-o", str(killed_out), "--workers", "1"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not (layer / "checkpoint.h5").is_file():
        assert killed.poll() is None, "the study ended before it wrote a checkpoint"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.3)  # a little further past the checkpoint: the kill loses those steps
    killed.send_signal(signal.SIGKILL)
    killed.wait(30)
    assert not (layer / "final.h5").exists(), "the layer finished before the kill: make it longer"

    rerun = subprocess.run([*STUDY_COMMAND, str(study_file), "-o", str(killed_out)], capture_output=True,
                           text=True, timeout=900)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert "simulation resumed from its checkpoint" in rerun.stdout

    for name in ("layers.csv", "strips.csv"):
        assert _table(killed_out / name) == _table(plain / name), name
    a = read_frame(plain / "layers" / "g0.5_s1" / "final.h5")
    b = read_frame(layer / "final.h5")
    assert np.array_equal(a.ids, b.ids)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)
