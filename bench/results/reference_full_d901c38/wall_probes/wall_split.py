"""Probe: finish_step's time with all walls, none, the plane alone, the blade alone (1 thread)."""
import sys, json, time, statistics
sys.path.insert(0, "/work/main/bench")
import numpy as np, numba
from engine_kernels import _run_state, _repeat_finish
from pathlib import Path
at = float(sys.argv[1]); threads = int(sys.argv[2]) if len(sys.argv) > 2 else 1
COH = (sys.argv[3] == "1") if len(sys.argv) > 3 else True
sim = _run_state(Path("/work/main/runs/reference_full_g05_s1/layers/g0.5_s1"), at, threads)
sim.step(0); sim._ensure_list(); numba.set_num_threads(threads)
if COH is not True: pass
COH = COH and sim._cohesive
lst, p = sim._list, sim._p
dt = sim.dt; n = len(p); nc = lst.part_bounds.shape[0] - 1
kind, geo, vel, coh = sim._wall_kind, sim._wall_geometry, sim._wall_velocity, sim._wall_cohesive()
def args(sel):
    return (p.velocities, p.omegas, p.kinematics, p.masses, p.inertia, p.inv_mass, p.inv_inertia, p.force,
            p.torque, lst.buf, lst.spans, sim._gravity, kind[sel].copy(), geo[sel].copy(), vel[sel].copy(), coh[sel].copy(),
            np.ascontiguousarray(p.wall_spring[:, sel]), np.ascontiguousarray(p.wall_flags[:, sel]),
            np.ascontiguousarray(p.wall_radius_jkr[:, sel]), sim._prm, COH, lst.reach,
            dt, dt, True, False, sim._box.periodic, sim._box.lo, sim._box.lengths, p.reference,
            0.5 * sim._skin, sim._removal_lo, sim._removal_hi, lst.part_bounds, np.zeros(nc),
            np.zeros(nc, np.int64), np.zeros(nc, np.int64), np.zeros(nc))
variants = {"all": np.array([0, 1]), "none": np.array([], dtype=np.int64), "plane": np.array([0]), "blade": np.array([1])}
print(kind, geo)
kin = p.kinematics
z = kin[:, 2] - kin[:, 3]
touch = int((z < 0).sum()); near = int((z < lst.reach).sum())
state = [p.kinematics, p.velocities, p.omegas, lst.buf, p.wall_spring, p.wall_flags, p.wall_radius_jkr]
saved = [a.copy() for a in state]
A = {k: args(v) for k, v in variants.items()}
for k in A: _repeat_finish(1, A[k])
res = {k: [] for k in A}
for r in range(5):
    for k in A:
        for a, s in zip(state, saved): a[...] = s
        A2 = args(variants[k])
        t = time.perf_counter(); _repeat_finish(20, A2); res[k].append((time.perf_counter() - t) / 20)
out = {"cohesive": bool(COH), "at": at, "threads": threads, "n": n, "touch_floor": touch, "within_reach_floor": near,
       **{k + "_ns_per_particle": round(statistics.median(v) / n * 1e9, 1) for k, v in res.items()},
       **{k + "_min": round(min(v) / n * 1e9, 1) for k, v in res.items()}}
print(json.dumps(out))
