import sys, json, time, statistics
sys.path.insert(0, "/work/main/bench")
import numpy as np, numba
from numba import njit
from engine_kernels import _run_state
from pathlib import Path
from powderbed.engine.forces import wall_forces_on

@njit
def pass_coh(k, idx, kin, kind, geo, vel, coh, sp, fl, aj, prm, reach, dt, out):
    for _ in range(k):
        for m in range(idx.shape[0]):
            i = idx[m]
            fx, fy, fz, qx, qy, qz, w = wall_forces_on(i, kin, kind, geo, vel, coh, sp, fl, aj, prm, True, reach, dt, False)
            out[i, 0] = fx; out[i, 1] = fy; out[i, 2] = fz; out[i, 3] = qx; out[i, 4] = qy; out[i, 5] = qz

from powderbed.engine.walls import wall_contact

@njit
def pass_guard(k, idx, kin, kind, geo, vel, coh, sp, fl, aj, prm, reach, dt, out):
    for _ in range(k):
        for m in range(idx.shape[0]):
            i = idx[m]
            r = kin[i, 3]
            near = False
            for w in range(kind.shape[0]):
                ov = wall_contact(kind[w], geo[w], kin[i, 0], kin[i, 1], kin[i, 2], r)[0]
                if ov > -reach or fl[i, w] != 0:
                    near = True
            if near:
                fx, fy, fz, qx, qy, qz, w = wall_forces_on(i, kin, kind, geo, vel, coh, sp, fl, aj, prm, True, reach, dt, False)
            else:
                fx = fy = fz = qx = qy = qz = 0.0
            out[i, 0] = fx; out[i, 1] = fy; out[i, 2] = fz; out[i, 3] = qx; out[i, 4] = qy; out[i, 5] = qz

@njit
def pass_dry(k, idx, kin, kind, geo, vel, coh, sp, fl, aj, prm, reach, dt, out):
    for _ in range(k):
        for m in range(idx.shape[0]):
            i = idx[m]
            fx, fy, fz, qx, qy, qz, w = wall_forces_on(i, kin, kind, geo, vel, coh, sp, fl, aj, prm, False, 0.0, dt, False)
            out[i, 0] = fx; out[i, 1] = fy; out[i, 2] = fz; out[i, 3] = qx; out[i, 4] = qy; out[i, 5] = qz

at = float(sys.argv[1])
sim = _run_state(Path("/work/main/runs/reference_full_g05_s1/layers/g0.5_s1"), at, 1)
sim.step(0); sim._ensure_list(); numba.set_num_threads(1)
p, lst = sim._p, sim._list
kin = p.kinematics; n = len(p)
out = np.zeros((n, 6))
wk = (sim._wall_kind, sim._wall_geometry, sim._wall_velocity, sim._wall_cohesive())
z = kin[:, 2] - kin[:, 3]
xf = sim._wall_geometry[1, 0]
far = np.nonzero(z > 5e-6)[0]
touch = np.nonzero(z < 0)[0]
print("reach", lst.reach, "skin", sim._skin); print("far", far.size, "touch", touch.size, "blade near", int((np.abs(kin[:,0]-xf) < 2*kin[:,3]).sum()), "flags nonzero", int((p.wall_flags != 0).sum()))
sets = {"far": far, "touch": touch, "all": np.arange(n)}
sp0, fl0, aj0 = p.wall_spring.copy(), p.wall_flags.copy(), p.wall_radius_jkr.copy()
res = {}
fns = {"coh": pass_coh, "guard": pass_guard, "dry": pass_dry}
for name, idx in sets.items():
    for fn, f in fns.items():
        f(1, idx, kin, *wk, sp0.copy(), fl0.copy(), aj0.copy(), sim._prm, lst.reach, sim.dt, out)
        res[fn + "_" + name] = []
for r in range(7):
    for name, idx in sets.items():
        for fn, f in fns.items():
            sp, fl, aj = sp0.copy(), fl0.copy(), aj0.copy()
            t = time.perf_counter(); f(20, idx, kin, *wk, sp, fl, aj, sim._prm, lst.reach, sim.dt, out)
            res[fn + "_" + name].append((time.perf_counter() - t) / 20 / idx.size * 1e9)
print(json.dumps({k: round(min(v), 1) for k, v in res.items()}))
