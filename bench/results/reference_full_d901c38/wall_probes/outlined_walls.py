import math
import numpy as np
from numba import njit
from powderbed.engine.laws import (P_OVERLAP_LIMIT, contact_force, overlap_beyond_equilibrium, resistance_torque,
                                   wall_damping_cap)
from powderbed.engine.walls import KIND_BLADE, wall_contact


@njit(fastmath=False)
def _one_wall(i, w, overlap, nx, ny, nz, kin, wall_kind, wall_velocity, wall_spring, wall_flags, wall_radius_jkr,
              prm, cohesive, dt, resist):
    r = kin[i, 3]
    wx = r * kin[i, 7]
    wy = r * kin[i, 8]
    wz = r * kin[i, 9]
    vwall = wall_velocity[w] if wall_kind[w] == KIND_BLADE else 0.0
    vx = kin[i, 4] - vwall - (wy * nz - wz * ny)
    vy = kin[i, 5] - (wz * nx - wx * nz)
    vz = kin[i, 6] - (wx * ny - wy * nx)
    (gx, gy, gz, tx, ty, tz, sx, sy, sz, fl, a) = contact_force(
        nx, ny, nz, overlap, vx, vy, vz, r, cohesive, prm, dt,
        wall_spring[i, w, 0], wall_spring[i, w, 1], wall_spring[i, w, 2], wall_flags[i, w],
        wall_radius_jkr[i, w], wall_damping_cap(prm, r * r * r))
    wall_spring[i, w, 0] = sx
    wall_spring[i, w, 1] = sy
    wall_spring[i, w, 2] = sz
    wall_flags[i, w] = fl
    wall_radius_jkr[i, w] = a
    mx = 0.0
    my = 0.0
    mz = 0.0
    if resist:
        mx, my, mz, r0, r1, r2, phi = resistance_torque(
            nx, ny, nz, overlap, vx, vy, vz, kin[i, 7], kin[i, 8], kin[i, 9], r, prm, dt,
            wall_spring[i, w, 3], wall_spring[i, w, 4], wall_spring[i, w, 5], wall_spring[i, w, 6],
            wall_damping_cap(prm, r * r * r))
        wall_spring[i, w, 3] = r0
        wall_spring[i, w, 4] = r1
        wall_spring[i, w, 5] = r2
        wall_spring[i, w, 6] = phi
    worst = 0.0
    if overlap > prm[P_OVERLAP_LIMIT] * r:
        excess = overlap_beyond_equilibrium(overlap, r, prm) if cohesive else overlap
        worst = excess / r
    return gx, gy, gz, tx, ty, tz, mx, my, mz, worst


@njit(inline="always")
def wall_forces_on_outlined(i, kin, wall_kind, wall_geometry, wall_velocity, wall_cohesive, wall_spring, wall_flags,
                            wall_radius_jkr, prm, cohesive_material, reach_extra, dt, resist):
    fx = 0.0
    fy = 0.0
    fz = 0.0
    qx = 0.0
    qy = 0.0
    qz = 0.0
    worst = 0.0
    r = kin[i, 3]
    for w in range(wall_kind.shape[0]):
        overlap, nx, ny, nz = wall_contact(wall_kind[w], wall_geometry[w], kin[i, 0], kin[i, 1], kin[i, 2], r)
        cohesive = cohesive_material and wall_cohesive[w]
        reach = reach_extra if cohesive else 0.0
        if overlap <= -reach:
            if wall_flags[i, w] != 0:
                wall_flags[i, w] = 0
                for d in range(wall_spring.shape[2]):
                    wall_spring[i, w, d] = 0.0
                wall_radius_jkr[i, w] = 0.0
            continue
        gx, gy, gz, tx, ty, tz, mx, my, mz, excess = _one_wall(
            i, w, overlap, nx, ny, nz, kin, wall_kind, wall_velocity, wall_spring, wall_flags, wall_radius_jkr, prm,
            cohesive, dt, resist)
        fx += gx
        fy += gy
        fz += gz
        qx -= r * (ny * tz - nz * ty)
        qy -= r * (nz * tx - nx * tz)
        qz -= r * (nx * ty - ny * tx)
        if resist:
            qx += mx
            qy += my
            qz += mz
        if excess > worst:
            worst = excess
    return fx, fy, fz, qx, qy, qz, worst
