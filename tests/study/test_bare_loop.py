"""bench/bare_loop.py: the calibration loop computes the engine's contact law (else it calibrates nothing)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import bare_loop  # noqa: E402

from powderbed import Material  # noqa: E402
from powderbed.engine import Simulation  # noqa: E402

DT = 2e-7
R = 18.5e-6  # m, the median particle
SPEED = 0.01  # m/s, each sphere towards the other


def _pair(box):
    positions = np.array([[0.5e-3 - R - 1e-6, 0.5e-3, 0.5e-3], [0.5e-3 + R + 1e-6, 0.5e-3, 0.5e-3]])
    return positions, np.array([R, R])


def test_a_head_on_collision_rebounds_as_in_the_engine():
    box = np.array([1e-3, 1e-3, 1e-3])
    positions, radii = _pair(box)
    material = Material()
    loop = bare_loop.BareLoop(positions, radii, box, material, DT, 1)
    loop.vel[:, 0] = [SPEED, -SPEED] if loop.ids[0] == 0 else [-SPEED, SPEED]
    sim = Simulation(material, box_lo=(0, 0, 0), box_hi=box, periodic=(True, True, False), dt=DT)
    sim.add_particles(positions, radii, velocities=[[SPEED, 0, 0], [-SPEED, 0, 0]])
    steps = 4000  # the pair meets after about 500 steps and separates well within this
    bare_loop.run_bare(loop, steps)
    sim.step(steps)
    bare_v = loop.vel[np.argsort(loop.ids), 0]
    e_bare = (bare_v[1] - bare_v[0]) / (2 * SPEED)
    e_engine = (sim.velocities[1, 0] - sim.velocities[0, 0]) / (2 * SPEED)
    assert 0.2 < e_engine < 0.8  # a real, damped rebound (SPEC 2.1 gives 0.31 for this pair at 20 mm/s)
    assert e_bare == pytest.approx(e_engine, rel=0.02)
    assert loop.rebuilds >= 2  # the approach moved the pair beyond half the skin: the list was rebuilt


def test_bad_arguments_are_refused(capsys):
    with pytest.raises(SystemExit):
        bare_loop.main(["--threads", "0"])
    assert "--threads 0 must be at least 1" in capsys.readouterr().err
