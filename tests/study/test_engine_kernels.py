"""bench/engine_kernels.py: the kernels timed alone on a run's state, split by wall."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import engine_kernels  # noqa: E402


def test_wall_split_counts_each_walls_contacts_and_leaves_the_run_state_alone(tiny_spreading_run):
    sim = engine_kernels._run_state(tiny_spreading_run, 0.02, 1)
    sim.step(0)
    sim._ensure_list()
    p = sim._p
    before = [a.copy() for a in (p.kinematics, p.wall_spring, p.wall_flags, p.wall_radius_jkr, sim._list.spring)]
    timing = engine_kernels.time_kernels(sim, 1, repeats=2, rounds=2, each_wall=True)
    after = (p.kinematics, p.wall_spring, p.wall_flags, p.wall_radius_jkr, sim._list.spring)
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    n_walls = len(sim._wall_kind)
    assert n_walls == 2  # the substrate and the blade
    for key in ["pair_s", "finish_s", "finish_no_walls_s"] + [f"finish_wall_{k}_s" for k in range(n_walls)]:
        assert len(timing[key]) == 2 and all(t > 0 for t in timing[key])
    split = engine_kernels._wall_split(sim, timing)
    # the substrate is the plane z = 0: its contacts are the spheres reaching below it
    kin = p.kinematics
    assert split["wall_0_plane_contacts"] == int((kin[:, 3] - kin[:, 2] > 0).sum()) > 0
    assert split["wall_0_plane_within_reach"] >= split["wall_0_plane_contacts"]
    assert split["wall_1_blade_contacts"] <= split["wall_1_blade_within_reach"]
    assert {"particle_ns_no_walls", "walls_ns_per_particle", "wall_0_plane_ns_per_particle",
            "wall_1_blade_ns_per_particle"} <= set(split)
