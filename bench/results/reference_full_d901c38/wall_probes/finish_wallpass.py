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
def particle_force_copy(i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags,
                   wall_radius_jkr, prm, cohesive_material, reach_extra, dt, resist):
    """Contact force (N) and torque (N m) on particle i: its chunk-buffer entries (cleared
    for the next ``pair_forces``) + the walls; gravity is not included.

    ``resist``: rolling / twisting resistance at the walls (``wall_forces_on``).
    Returns (fx, fy, fz, tx, ty, tz, worst) with worst = largest wall overlap / R_i.
    """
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
    if wall_kind.shape[0] > 0:
        gx, gy, gz, tx, ty, tz, worst = wall_forces_on(
            i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags, wall_radius_jkr, prm,
            cohesive_material, reach_extra, dt, resist)
        fx += gx
        fy += gy
        fz += gz
        qx += tx
        qy += ty
        qz += tz
    return fx, fy, fz, qx, qy, qz, worst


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


@njit(parallel=True)
def finish_step_copy(velocities, omegas, kin, masses, inertia, inv_mass, inv_inertia, force, torque, buf,
                spans, gravity, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                wall_spring, wall_flags, wall_radius_jkr, prm, cohesive, reach_extra, dt, kick_dt, start_next,
                with_energy, periodic, box_lo, box_len, reference, half_skin, removal_lo, removal_hi, part_bounds,
                worst_wall, bad_out, flags_out, energy_out):
    """Per particle: total force and torque, v += kick_dt/2 F/m (the step's second half kick)
    and, with ``start_next``, the next step's first half kick and drift. ``force`` and
    ``torque`` are stored only at the end of a step without ``start_next`` (they are needed
    only for the first half kick of the next call).

    ``cohesive``: the material is cohesive (else no wall applies JKR / van der Waals,
    whatever ``wall_cohesive`` says).

    Per chunk c: ``worst_wall[c]`` largest wall overlap / R, ``bad_out[c]`` 1 on a
    non-finite velocity, ``flags_out[c]`` 1 if a rebuild is needed, ``energy_out[c]`` (with
    ``with_energy``, else untouched) the kinetic energy (J) at the end of the step.
    """
    half = 0.5 * kick_dt
    half_next = 0.5 * dt
    resist = prm[P_MU_ROLL] > 0.0 or prm[P_TWIST] > 0.0
    limit2 = half_skin * half_skin
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    px, py, pz = 1 if periodic[0] else 0, 1 if periodic[1] else 0, 1 if periodic[2] else 0
    lox, loy, loz = box_lo[0], box_lo[1], box_lo[2]
    lenx, leny, lenz = box_len[0], box_len[1], box_len[2]
    rlx, rly, rlz = removal_lo[0], removal_lo[1], removal_lo[2]
    rhx, rhy, rhz = removal_hi[0], removal_hi[1], removal_hi[2]
    for c in prange(part_bounds.shape[0] - 1):
        worst = 0.0
        bad = 0
        flag = 0
        energy = 0.0
        for i in range(part_bounds[c], part_bounds[c + 1]):
            # the cohesion switch is a compile-time constant of each inlined copy, as in
            # ``pair_forces``: the non-cohesive copy carries no JKR code (whose cube roots the
            # compiler would otherwise hoist out of the wall loop and evaluate for every particle)
            # (rolling / twisting resistance likewise in the cohesive copies; in the dry one it is
            # read at run time, which leaves its code as it was: measured bit-identical)
            if cohesive:
                if resist:
                    fx, fy, fz, qx, qy, qz, w = particle_force_copy(
                        i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                        wall_spring, wall_flags, wall_radius_jkr, prm, True, reach_extra, dt, True)
                else:
                    fx, fy, fz, qx, qy, qz, w = particle_force_copy(
                        i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                        wall_spring, wall_flags, wall_radius_jkr, prm, True, reach_extra, dt, False)
            else:
                fx, fy, fz, qx, qy, qz, w = particle_force_copy(
                    i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                    wall_spring, wall_flags, wall_radius_jkr, prm, False, 0.0, dt, resist)
            if w > worst:
                worst = w
            # total force with gravity (N), as stored for ``kick_drift`` (the same arithmetic,
            # so that a run continued from a state is bit-identical)
            m = masses[i]
            fx += m * gx
            fy += m * gy
            fz += m * gz
            im = inv_mass[i]
            ii = inv_inertia[i]
            ax = fx * im
            ay = fy * im
            az = fz * im
            bx = qx * ii
            by = qy * ii
            bz = qz * ii
            vx = velocities[i, 0] + half * ax
            vy = velocities[i, 1] + half * ay
            vz = velocities[i, 2] + half * az
            wx = omegas[i, 0] + half * bx
            wy = omegas[i, 1] + half * by
            wz = omegas[i, 2] + half * bz
            if not math.isfinite(vx + vy + vz + wx + wy + wz):
                bad = 1
            if with_energy:
                energy += 0.5 * (masses[i] * (vx * vx + vy * vy + vz * vz) + inertia[i] * (wx * wx + wy * wy + wz * wz))
            velocities[i, 0] = vx
            velocities[i, 1] = vy
            velocities[i, 2] = vz
            omegas[i, 0] = wx
            omegas[i, 1] = wy
            omegas[i, 2] = wz
            if start_next:
                m0, out0 = _drift_axis(i, 0, velocities, omegas, half_next * ax, half_next * bx, dt, px, lox, lenx,
                                       reference, rlx, rhx, kin)
                m1, out1 = _drift_axis(i, 1, velocities, omegas, half_next * ay, half_next * by, dt, py, loy, leny,
                                       reference, rly, rhy, kin)
                m2, out2 = _drift_axis(i, 2, velocities, omegas, half_next * az, half_next * bz, dt, pz, loz, lenz,
                                       reference, rlz, rhz, kin)
                if m0 + m1 + m2 > limit2 or out0 + out1 + out2 > 0:
                    flag = 1
            else:
                force[i, 0] = fx
                force[i, 1] = fy
                force[i, 2] = fz
                torque[i, 0] = qx
                torque[i, 1] = qy
                torque[i, 2] = qz
        worst_wall[c] = worst
        bad_out[c] = bad
        flags_out[c] = flag
        if with_energy:
            energy_out[c] = energy




@njit(parallel=True)
def finish_step_guard(velocities, omegas, kin, masses, inertia, inv_mass, inv_inertia, force, torque, buf,
                spans, gravity, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                wall_spring, wall_flags, wall_radius_jkr, prm, cohesive, reach_extra, dt, kick_dt, start_next,
                with_energy, periodic, box_lo, box_len, reference, half_skin, removal_lo, removal_hi, part_bounds,
                worst_wall, bad_out, flags_out, energy_out):
    """Per particle: total force and torque, v += kick_dt/2 F/m (the step's second half kick)
    and, with ``start_next``, the next step's first half kick and drift. ``force`` and
    ``torque`` are stored only at the end of a step without ``start_next`` (they are needed
    only for the first half kick of the next call).

    ``cohesive``: the material is cohesive (else no wall applies JKR / van der Waals,
    whatever ``wall_cohesive`` says).

    Per chunk c: ``worst_wall[c]`` largest wall overlap / R, ``bad_out[c]`` 1 on a
    non-finite velocity, ``flags_out[c]`` 1 if a rebuild is needed, ``energy_out[c]`` (with
    ``with_energy``, else untouched) the kinetic energy (J) at the end of the step.
    """
    half = 0.5 * kick_dt
    half_next = 0.5 * dt
    resist = prm[P_MU_ROLL] > 0.0 or prm[P_TWIST] > 0.0
    limit2 = half_skin * half_skin
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    px, py, pz = 1 if periodic[0] else 0, 1 if periodic[1] else 0, 1 if periodic[2] else 0
    lox, loy, loz = box_lo[0], box_lo[1], box_lo[2]
    lenx, leny, lenz = box_len[0], box_len[1], box_len[2]
    rlx, rly, rlz = removal_lo[0], removal_lo[1], removal_lo[2]
    rhx, rhy, rhz = removal_hi[0], removal_hi[1], removal_hi[2]
    for c in prange(part_bounds.shape[0] - 1):
        worst = 0.0
        bad = 0
        flag = 0
        energy = 0.0
        for i in range(part_bounds[c], part_bounds[c + 1]):
            # the cohesion switch is a compile-time constant of each inlined copy, as in
            # ``pair_forces``: the non-cohesive copy carries no JKR code (whose cube roots the
            # compiler would otherwise hoist out of the wall loop and evaluate for every particle)
            # (rolling / twisting resistance likewise in the cohesive copies; in the dry one it is
            # read at run time, which leaves its code as it was: measured bit-identical)
            if cohesive:
                if resist:
                    fx, fy, fz, qx, qy, qz, w = particle_force_guard(
                        i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                        wall_spring, wall_flags, wall_radius_jkr, prm, True, reach_extra, dt, True)
                else:
                    fx, fy, fz, qx, qy, qz, w = particle_force_guard(
                        i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                        wall_spring, wall_flags, wall_radius_jkr, prm, True, reach_extra, dt, False)
            else:
                fx, fy, fz, qx, qy, qz, w = particle_force_guard(
                    i, kin, buf, spans, wall_kind, wall_geometry, wall_velocity, wall_cohesive,
                    wall_spring, wall_flags, wall_radius_jkr, prm, False, 0.0, dt, resist)
            if w > worst:
                worst = w
            # total force with gravity (N), as stored for ``kick_drift`` (the same arithmetic,
            # so that a run continued from a state is bit-identical)
            m = masses[i]
            fx += m * gx
            fy += m * gy
            fz += m * gz
            im = inv_mass[i]
            ii = inv_inertia[i]
            ax = fx * im
            ay = fy * im
            az = fz * im
            bx = qx * ii
            by = qy * ii
            bz = qz * ii
            vx = velocities[i, 0] + half * ax
            vy = velocities[i, 1] + half * ay
            vz = velocities[i, 2] + half * az
            wx = omegas[i, 0] + half * bx
            wy = omegas[i, 1] + half * by
            wz = omegas[i, 2] + half * bz
            if not math.isfinite(vx + vy + vz + wx + wy + wz):
                bad = 1
            if with_energy:
                energy += 0.5 * (masses[i] * (vx * vx + vy * vy + vz * vz) + inertia[i] * (wx * wx + wy * wy + wz * wz))
            velocities[i, 0] = vx
            velocities[i, 1] = vy
            velocities[i, 2] = vz
            omegas[i, 0] = wx
            omegas[i, 1] = wy
            omegas[i, 2] = wz
            if start_next:
                m0, out0 = _drift_axis(i, 0, velocities, omegas, half_next * ax, half_next * bx, dt, px, lox, lenx,
                                       reference, rlx, rhx, kin)
                m1, out1 = _drift_axis(i, 1, velocities, omegas, half_next * ay, half_next * by, dt, py, loy, leny,
                                       reference, rly, rhy, kin)
                m2, out2 = _drift_axis(i, 2, velocities, omegas, half_next * az, half_next * bz, dt, pz, loz, lenz,
                                       reference, rlz, rhz, kin)
                if m0 + m1 + m2 > limit2 or out0 + out1 + out2 > 0:
                    flag = 1
            else:
                force[i, 0] = fx
                force[i, 1] = fy
                force[i, 2] = fz
                torque[i, 0] = qx
                torque[i, 1] = qy
                torque[i, 2] = qz
        worst_wall[c] = worst
        bad_out[c] = bad
        flags_out[c] = flag
        if with_energy:
            energy_out[c] = energy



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
