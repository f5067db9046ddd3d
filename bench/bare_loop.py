"""What a bare numba loop reaches on this machine, beside the engine (the calibration of PERFORMANCE.md).

    python bench/bare_loop.py [--n 20000] [--threads 1] [--steps 2000] [--rounds 3] [-o out.jsonl]

PERFORMANCE.md gives the speed of a bare numba loop on the settled bed (Hertz + Mindlin with
history + viscous damping + floor + gravity, float64, half Verlet list, per-thread force
buffers, particles sorted by cell at each rebuild) as the ceiling the engine can hope for, but
it was measured on an earlier machine. This is that loop, written as plainly as it can be: no
dashpot caps, no spring projection into the tangent plane, no overlap, finiteness or energy
guards, no removal bounds, one wall. Its force loop is written out here on purpose instead of
calling the engine's laws: it is the reference the engine is measured against. The list comes
from the engine's own builder (``neighbours.build_half_list``, ``split_rows``; rebuilds are rare
on a settled bed), the contact history is carried over by id pair at each rebuild. Each round runs ``--steps`` steps of
the bare loop and of the engine (``Simulation.step``, the same bed, dt and threads) in turn.

Prints one JSON line: particle-steps/s of each (median over rounds, and every round), their
ratio engine / bare, rebuilds, and the machine's CPU as numba's LLVM sees it.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jsonl import emit  # noqa: E402
from engine_throughput import DT  # noqa: E402
from settled_bed import settled_bed  # noqa: E402

from powderbed import Material  # noqa: E402
from powderbed.engine import PlaneWall, Simulation  # noqa: E402
from powderbed.engine import neighbours as nb  # noqa: E402

GRAVITY = -9.81  # m/s^2, along z
SKIN_PER_DIAMETER = 0.06  # the engine's default skin (docs/engine.md)


@njit(cache=True, inline="always")
def _contact(nx, ny, nz, xi, vx, vy, vz, r_eff, e_star, g_star, a_n, mu, dt, sx, sy, sz, touching):
    """Hertz + viscous damping + Mindlin with history and Coulomb cap (SPEC 2.1-2.2), bare:
    (force on i (3), tangential force (3), spring (3))."""
    v_n = vx * nx + vy * ny + vz * nz
    root = math.sqrt(r_eff * xi)
    fn = 4.0 / 3.0 * e_star * root * xi - 2.0 * a_n * e_star * root * v_n
    fn = fn if fn > 0.0 else 0.0
    vtx = vx - v_n * nx
    vty = vy - v_n * ny
    vtz = vz - v_n * nz
    if not touching:
        sx = 0.0
        sy = 0.0
        sz = 0.0
    sx += vtx * dt
    sy += vty * dt
    sz += vtz * dt
    k_t = 8.0 * g_star * root
    eta_t = 2.0 * a_n * e_star * root
    tx = -k_t * sx - eta_t * vtx
    ty = -k_t * sy - eta_t * vty
    tz = -k_t * sz - eta_t * vtz
    cap = mu * fn
    t2 = tx * tx + ty * ty + tz * tz
    if t2 > cap * cap:
        w = cap / math.sqrt(t2)
        tx *= w
        ty *= w
        tz *= w
        sx = -tx / k_t
        sy = -ty / k_t
        sz = -tz / k_t
    return fn * nx + tx, fn * ny + ty, fn * nz + tz, tx, ty, tz, sx, sy, sz


@njit(cache=True, parallel=True)
def bare_pair_forces(pos, vel, omg, rad, row_start, nbr, spring, touch, bounds, buf, box_len, prm, dt):
    """Pair forces into per-chunk buffers buf (chunks, N, 6), rows split by ``bounds``."""
    e_star, g_star, a_n, mu = prm[0], prm[1], prm[2], prm[3]
    lx, ly = box_len[0], box_len[1]
    for c in prange(bounds.shape[0] - 1):
        for i in range(bounds[c], bounds[c + 1]):
            fix = 0.0
            fiy = 0.0
            fiz = 0.0
            tix = 0.0
            tiy = 0.0
            tiz = 0.0
            ri = rad[i]
            for p in range(row_start[i], row_start[i + 1]):
                j = nbr[p]
                dx = nb.minimum_image(pos[i, 0] - pos[j, 0], lx, True)
                dy = nb.minimum_image(pos[i, 1] - pos[j, 1], ly, True)
                dz = pos[i, 2] - pos[j, 2]
                rj = rad[j]
                d2 = dx * dx + dy * dy + dz * dz
                r_sum = ri + rj
                if d2 >= r_sum * r_sum:
                    touch[p] = 0
                    continue
                dist = math.sqrt(d2)
                nx = dx / dist
                ny = dy / dist
                nz = dz / dist
                xi = r_sum - dist
                ai = ri - 0.5 * xi
                aj = rj - 0.5 * xi
                wx = ai * omg[i, 0] + aj * omg[j, 0]
                wy = ai * omg[i, 1] + aj * omg[j, 1]
                wz = ai * omg[i, 2] + aj * omg[j, 2]
                vx = vel[i, 0] - vel[j, 0] - (wy * nz - wz * ny)
                vy = vel[i, 1] - vel[j, 1] - (wz * nx - wx * nz)
                vz = vel[i, 2] - vel[j, 2] - (wx * ny - wy * nx)
                fx, fy, fz, tx, ty, tz, sx, sy, sz = _contact(nx, ny, nz, xi, vx, vy, vz, ri * rj / r_sum, e_star,
                                                              g_star, a_n, mu, dt, spring[p, 0], spring[p, 1],
                                                              spring[p, 2], touch[p] != 0)
                spring[p, 0] = sx
                spring[p, 1] = sy
                spring[p, 2] = sz
                touch[p] = 1
                cx = ny * tz - nz * ty
                cy = nz * tx - nx * tz
                cz = nx * ty - ny * tx
                fix += fx
                fiy += fy
                fiz += fz
                tix -= ai * cx
                tiy -= ai * cy
                tiz -= ai * cz
                buf[c, j, 0] -= fx
                buf[c, j, 1] -= fy
                buf[c, j, 2] -= fz
                buf[c, j, 3] -= aj * cx
                buf[c, j, 4] -= aj * cy
                buf[c, j, 5] -= aj * cz
            buf[c, i, 0] += fix
            buf[c, i, 1] += fiy
            buf[c, i, 2] += fiz
            buf[c, i, 3] += tix
            buf[c, i, 4] += tiy
            buf[c, i, 5] += tiz


@njit(cache=True, parallel=True)
def bare_finish(pos, vel, omg, rad, inv_m, inv_i, mass, buf, wall_spring, wall_touch, ref, part_bounds, prm, dt,
                box_len, half_skin, moved):
    """Per particle: buffer sums + floor contact + gravity, the second half kick, the next first
    half kick and drift; moved[c] = 1 if a particle of chunk c moved beyond half the skin."""
    e_star, g_star, a_n, mu = prm[0], prm[1], prm[2], prm[3]
    for c in prange(part_bounds.shape[0] - 1):
        flag = 0
        for i in range(part_bounds[c], part_bounds[c + 1]):
            f0 = 0.0
            f1 = 0.0
            f2 = 0.0
            f3 = 0.0
            f4 = 0.0
            f5 = 0.0
            for b in range(buf.shape[0]):
                f0 += buf[b, i, 0]
                f1 += buf[b, i, 1]
                f2 += buf[b, i, 2]
                f3 += buf[b, i, 3]
                f4 += buf[b, i, 4]
                f5 += buf[b, i, 5]
                for d in range(6):
                    buf[b, i, d] = 0.0
            r = rad[i]
            xi = r - pos[i, 2]
            if xi > 0.0:  # the floor z = 0, normal +z
                vx = vel[i, 0] - r * omg[i, 1]
                vy = vel[i, 1] + r * omg[i, 0]
                vz = vel[i, 2]
                fx, fy, fz, tx, ty, tz, sx, sy, sz = _contact(0.0, 0.0, 1.0, xi, vx, vy, vz, r, e_star, g_star, a_n,
                                                              mu, dt, wall_spring[i, 0], wall_spring[i, 1],
                                                              wall_spring[i, 2], wall_touch[i] != 0)
                wall_spring[i, 0] = sx
                wall_spring[i, 1] = sy
                wall_spring[i, 2] = sz
                wall_touch[i] = 1
                f0 += fx
                f1 += fy
                f2 += fz
                # torque of the tangential force at -r n: (-r n) x F_t
                f3 += r * ty
                f4 -= r * tx
            else:
                wall_touch[i] = 0
            f2 += mass[i] * GRAVITY
            # leapfrog: the second half kick and the next first half kick in one, then the drift
            am = dt * inv_m[i]
            ai = dt * inv_i[i]
            vx = vel[i, 0] + am * f0
            vy = vel[i, 1] + am * f1
            vz = vel[i, 2] + am * f2
            vel[i, 0] = vx
            vel[i, 1] = vy
            vel[i, 2] = vz
            omg[i, 0] += ai * f3
            omg[i, 1] += ai * f4
            omg[i, 2] += ai * f5
            x = pos[i, 0] + dt * vx
            y = pos[i, 1] + dt * vy
            x = x - box_len[0] if x >= box_len[0] else (x + box_len[0] if x < 0.0 else x)
            y = y - box_len[1] if y >= box_len[1] else (y + box_len[1] if y < 0.0 else y)
            pos[i, 0] = x
            pos[i, 1] = y
            pos[i, 2] += dt * vz
            ddx = nb.minimum_image(x - ref[i, 0], box_len[0], True)
            ddy = nb.minimum_image(y - ref[i, 1], box_len[1], True)
            ddz = pos[i, 2] - ref[i, 2]
            if ddx * ddx + ddy * ddy + ddz * ddz > half_skin * half_skin:
                flag = 1
        moved[c] = flag


class BareLoop:
    """The bare loop's state on a bed (box from 0; periodic in x and y; floor at z = 0)."""

    def __init__(self, positions, radii, box_hi, material: Material, dt: float, threads: int):
        self.dt, self.threads = dt, threads
        self.box_len = np.array(box_hi, dtype=float)
        self.prm = np.array([material.effective_modulus, material.effective_shear_modulus,
                             material.normal_dissipation, material.friction])
        n = len(radii)
        self.ids = np.arange(n)
        self.pos, self.rad = positions.copy(), radii.copy()
        self.vel, self.omg = np.zeros((n, 3)), np.zeros((n, 3))
        mass = material.density * 4.0 / 3.0 * np.pi * radii**3
        self.mass, self.inv_m, self.inv_i = mass, 1.0 / mass, 1.0 / (0.4 * mass * radii**2)
        self.wall_spring, self.wall_touch = np.zeros((n, 3)), np.zeros(n, np.uint8)
        self.skin = SKIN_PER_DIAMETER * 2.0 * float(radii.mean())
        self.rebuilds = 0
        self.pairs = None
        self._rebuild()

    def _rebuild(self) -> None:
        lo, hi = np.zeros(3), self.box_len.copy()
        hi[2] = max(hi[2], float(self.pos[:, 2].max()) + 1e-6)
        periodic = np.array([True, True, False])
        reach = 2.0 * float(self.rad.max()) + self.skin
        origin, length, count = nb.cell_grid(self.pos, lo, hi, periodic, reach)
        keys = nb.cell_keys(self.pos, origin, length, count)
        order = np.argsort(keys, kind="stable")
        for name in ("ids", "pos", "rad", "vel", "omg", "mass", "inv_m", "inv_i", "wall_spring", "wall_touch"):
            setattr(self, name, getattr(self, name)[order])
        start = nb.cell_starts(keys[order], int(count.prod()))
        row_start, nbr = nb.build_half_list(self.pos, self.rad, start, origin, length, count, periodic,
                                            self.box_len, self.skin)
        spring, touch = np.zeros((nbr.size, 3)), np.zeros(nbr.size, np.uint8)
        owner = np.repeat(np.arange(len(self.rad)), np.diff(row_start))
        new_keys = self._pair_keys(self.ids[owner], self.ids[nbr])
        if self.pairs is not None:  # carry the history over by id pair
            old_keys, old_spring, old_touch = self.pairs
            at = np.searchsorted(old_keys, new_keys)
            at[at >= old_keys.size] = 0
            hit = old_keys[at] == new_keys if old_keys.size else np.zeros(new_keys.size, bool)
            spring[hit], touch[hit] = old_spring[at[hit]], old_touch[at[hit]]
        self.row_start, self.nbr, self.spring, self.touch, self.owner_keys = row_start, nbr, spring, touch, new_keys
        self.bounds, _ = nb.split_rows(row_start, nbr, self.threads)
        self.part_bounds = np.linspace(0, len(self.rad), self.threads + 1).astype(np.int64)
        self.buf = np.zeros((self.threads, len(self.rad), 6))
        self.ref = self.pos.copy()
        self.rebuilds += 1

    def _pair_keys(self, a, b):
        n = np.int64(len(self.rad))
        lo, hi = np.minimum(a, b).astype(np.int64), np.maximum(a, b).astype(np.int64)
        return lo * n + hi

    def _save_pairs(self) -> None:
        order = np.argsort(self.owner_keys)
        self.pairs = (self.owner_keys[order], self.spring[order], self.touch[order])


@njit(cache=True)
def _bare_steps(n_steps, pos, vel, omg, rad, row_start, nbr, spring, touch, bounds, buf, box_len, prm, dt, inv_m,
                inv_i, mass, wall_spring, wall_touch, ref, part_bounds, half_skin):
    """Up to n_steps of the bare loop without Python between steps; returns (steps done, 1 if the
    list must be rebuilt before the next step)."""
    moved = np.zeros(part_bounds.shape[0] - 1, dtype=np.int64)
    for s in range(n_steps):
        bare_pair_forces(pos, vel, omg, rad, row_start, nbr, spring, touch, bounds, buf, box_len, prm, dt)
        bare_finish(pos, vel, omg, rad, inv_m, inv_i, mass, buf, wall_spring, wall_touch, ref, part_bounds, prm, dt,
                    box_len, half_skin, moved)
        if moved.max() > 0:
            return s + 1, 1
    return n_steps, 0


def run_bare(loop: BareLoop, n_steps: int) -> None:
    """``n_steps`` of ``loop`` with a compiled step loop, rebuilding where needed."""
    numba.set_num_threads(loop.threads)
    done = 0
    while done < n_steps:
        steps, rebuild = _bare_steps(n_steps - done, loop.pos, loop.vel, loop.omg, loop.rad, loop.row_start, loop.nbr,
                                     loop.spring, loop.touch, loop.bounds, loop.buf, loop.box_len, loop.prm, loop.dt,
                                     loop.inv_m, loop.inv_i, loop.mass, loop.wall_spring, loop.wall_touch, loop.ref,
                                     loop.part_bounds, 0.5 * loop.skin)
        done += steps
        if rebuild:
            loop._save_pairs()
            loop._rebuild()


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="particles of the settled bed (default 20000)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=2000, help="steps per round and engine")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("-o", "--output", type=Path, help="append the JSON line to this file")
    args = ap.parse_args(argv)
    for name in ("n", "threads", "steps", "rounds"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} {getattr(args, name)} must be at least 1")

    positions, radii, box_lo, box_hi = settled_bed(args.n, 1, log=lambda *a: None)
    material = Material()
    bare = BareLoop(positions - box_lo, radii, box_hi - box_lo, material, DT, args.threads)
    sim = Simulation(material, box_lo=box_lo, box_hi=box_hi, periodic=(True, True, False), dt=DT,
                     threads=args.threads)
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_particles(positions, radii)
    run_bare(bare, 20)  # compile and warm both
    sim.step(20)
    rates = {"bare": [], "engine": []}
    for _ in range(args.rounds):
        for name, advance in (("bare", lambda k: run_bare(bare, k)), ("engine", sim.step)):
            start = time.perf_counter()
            advance(args.steps)
            rates[name].append(args.n * args.steps / (time.perf_counter() - start))
    bare_rate, engine_rate = statistics.median(rates["bare"]), statistics.median(rates["engine"])
    record = {"n": args.n, "threads": args.threads, "steps": args.steps, "dt": DT,
              "bare_particle_steps_per_s": round(bare_rate), "engine_particle_steps_per_s": round(engine_rate),
              "engine_over_bare": round(engine_rate / bare_rate, 3),
              "rounds": {k: [round(v) for v in vs] for k, vs in rates.items()},
              "bare_rebuilds": bare.rebuilds, "engine_rebuilds": sim.rebuild_count,
              # the same bed at rest in both (a bare loop that blew up would be no calibration)
              "kinetic_energy_J": {"bare": float(0.5 * (bare.mass * (bare.vel**2).sum(axis=1)).sum()),
                                   "engine": sim.kinetic_energy()},
              "mean_z_m": {"bare": float(bare.pos[:, 2].mean()), "engine": float(sim.positions[:, 2].mean())},
              "cpu": numba.config.CPU_NAME or __import__("llvmlite.binding", fromlist=["x"]).get_host_cpu_name()}
    return emit(record, args.output)


if __name__ == "__main__":
    main()
