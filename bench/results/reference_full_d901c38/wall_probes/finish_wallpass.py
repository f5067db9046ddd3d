import sys, json, time, statistics, math
sys.path.insert(0, "/work/main/bench")
import numpy as np, numba
from numba import njit, prange
from engine_kernels import _run_state
from pathlib import Path
from powderbed.engine.forces import wall_forces_on
from powderbed.engine.walls import wall_contact
from powderbed.engine.integrator import _drift_axis, finish_step
from powderbed.engine.laws import P_MU_ROLL, P_TWIST

@njit(inline="always")
def particle_force_guard(i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wf, slot,
                   wall_radius_jkr, prm, cohesive_material, reach_extra, dt, resist):
    fx = 0.0
    fy = 0.0
    fz = 0.0
    qx = 0.0
    qy = 0.0
    qz = 0.0
    for b in range(spans.shape[0]):
        if spans[b, 0] <= i < spans[b, 1] or spans[b, 2] <= i < spans[b, 3]:
            fx += buf[b, i, 0]
            fy += buf[b, i, 1]
            fz += buf[b, i, 2]
            qx += buf[b, i, 3]
            qy += buf[b, i, 4]
            qz += buf[b, i, 5]
            for d in range(6):
                buf[b, i, d] = 0.0
    worst = 0.0
    s = slot[i]
    if s >= 0:
        fx += wf[s, 0]
        fy += wf[s, 1]
        fz += wf[s, 2]
        qx += wf[s, 3]
        qy += wf[s, 4]
        qz += wf[s, 5]
        worst = wf[s, 6]
    else:
        fx += 0.0
        fy += 0.0
        fz += 0.0
        qx += 0.0
        qy += 0.0
        qz += 0.0
    return fx, fy, fz, qx, qy, qz, worst


@njit(parallel=True)
def wall_pass(kin, near, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags,
              wall_radius_jkr, prm, reach_extra, dt, bounds, wf):
    for c in prange(bounds.shape[0] - 1):
        for m in range(bounds[c], bounds[c + 1]):
            i = near[m]
            gx, gy, gz, tx, ty, tz, w = wall_forces_on(i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                                                       wall_spring, wall_flags, wall_radius_jkr, prm, True, reach_extra,
                                                       dt, False)
            wf[m, 0] = gx
            wf[m, 1] = gy
            wf[m, 2] = gz
            wf[m, 3] = tx
            wf[m, 4] = ty
            wf[m, 5] = tz
            wf[m, 6] = w



# The copies of the engine's per-particle kernel, built from its source when the probe runs (so they follow
# the engine): ``particle_force_copy`` / ``finish_step_copy`` unchanged, ``finish_step_guard`` the same loop
# calling ``particle_force_guard`` (above: the walls' sums read from a slot instead of computed).
_forces = Path("/work/main/src/powderbed/engine/forces.py").read_text()
_integ = Path("/work/main/src/powderbed/engine/integrator.py").read_text()
_pf = _forces[_forces.index('@njit(cache=True, inline="always")\ndef particle_force('):]
_fs = _integ[_integ.index("@njit(cache=True, parallel=True)\ndef finish_step("):
             _integ.index("@njit(cache=True)\ndef kinetic_energy")]
_src = (_pf.replace("def particle_force(", "def particle_force_copy(")
        + _fs.replace("def finish_step(", "def finish_step_copy(").replace("particle_force(", "particle_force_copy(")
        + _fs.replace("def finish_step(", "def finish_step_guard(").replace("particle_force(", "particle_force_guard("))
exec(compile(_src.replace("cache=True, ", ""), "finish_wallpass_copies", "exec"))

@njit
def rep_engine(k, args):
    for _ in range(k):
        finish_step(*args)
@njit
def rep_copy(k, args):
    for _ in range(k):
        finish_step_copy(*args)
@njit
def rep_guard(k, args, wargs):
    for _ in range(k):
        wall_pass(*wargs)
        finish_step_guard(*args)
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
variants = {"engine": (rep_engine, np.array([0, 1])), "copy": (rep_copy, np.array([0, 1])), "guard": (rep_guard, np.array([0, 1])), "none": (rep_engine, np.array([], dtype=np.int64))}
print(kind, geo)
kin = p.kinematics
z = kin[:, 2] - kin[:, 3]
touch = int((z < 0).sum()); near = int((z < lst.reach).sum())
state = [p.kinematics, p.velocities, p.omegas, lst.buf, p.wall_spring, p.wall_flags, p.wall_radius_jkr]
saved = [a.copy() for a in state]
z = kin[:, 2] - kin[:, 3]
from powderbed.engine.walls import wall_contact as _wc
ov = np.array([[_wc(kind[w], geo[w], x, y, zz, r)[0] for w in range(len(kind))] for x, y, zz, r in kin[:, :4]])
near_mask = (ov > -(lst.reach + sim._skin)).any(axis=1) | (p.wall_flags != 0).any(axis=1)
near_idx = np.nonzero(near_mask)[0].astype(np.int64)
slot = np.full(n, -1, dtype=np.int64); slot[near_idx] = np.arange(near_idx.size)
wf = np.zeros((near_idx.size, 7))
nb = np.linspace(0, near_idx.size, nc + 1).astype(np.int64)
print("near", near_idx.size)
def gargs():
    a = list(args(np.array([0, 1])))
    a[16] = wf; a[17] = slot
    w = (kin, near_idx, kind, geo, vel, coh, p.wall_spring, p.wall_flags, p.wall_radius_jkr, sim._prm, lst.reach, dt, nb, wf)
    return tuple(a), w
A = {k: args(v[1]) for k, v in variants.items() if k != "guard"}
A["guard"] = gargs()
for k in A:
    if k == "guard": rep_guard(1, *A[k])
    else: variants[k][0](1, A[k])
for a, s_ in zip(state, saved): a[...] = s_
variants["engine"][0](1, args(np.array([0, 1])))
ref = [p.velocities.copy(), p.omegas.copy(), p.kinematics.copy(), p.wall_spring.copy(), p.wall_flags.copy()]
for a, s_ in zip(state, saved): a[...] = s_
rep_guard(1, *gargs())
got = [p.velocities, p.omegas, p.kinematics, p.wall_spring, p.wall_flags]
# (the engine variant writes copies of the wall history, so only the kinematics are compared)
print("velocities, spins, positions bit-identical after one step:",
      all(np.array_equal(x, y) and (np.signbit(x) == np.signbit(y)).all() for x, y in zip(ref[:3], got[:3])))
res = {k: [] for k in A}
for r in range(int(__import__("os").environ.get("ROUNDS", "9"))):
    for k in A:
        for a, s in zip(state, saved): a[...] = s
        if k == "guard":
            A2 = gargs(); t = time.perf_counter(); rep_guard(20, *A2)
        else:
            A2 = args(variants[k][1]); t = time.perf_counter(); variants[k][0](20, A2)
        res[k].append((time.perf_counter() - t) / 20)
out = {"cohesive": bool(COH), "at": at, "threads": threads, "n": n, "touch_floor": touch, "within_reach_floor": near,
       **{k + "_ns_per_particle": round(statistics.median(v) / n * 1e9, 1) for k, v in res.items()},
       **{k + "_min": round(min(v) / n * 1e9, 1) for k, v in res.items()}}
print(json.dumps(out))
