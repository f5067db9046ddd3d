"""How many listed pairs the vectorised cohesive loop hands to the scalar law (two Newton steps not enough)."""
import sys, json
sys.path.insert(0, "/work/main/bench")
import numpy as np
from numba import njit
from pathlib import Path
from engine_kernels import _run_state
from powderbed.engine.laws import _jkr_radius_two_steps, _jkr_radius, _neck_breaks, P_JKR_C, FLAG_NECK
from powderbed.engine.neighbours import minimum_image

@njit
def count(kin, owner, neighbours, flags, radius_jkr, prm, px, py, pz, lx, ly, lz):
    c = prm[P_JKR_C]
    necks = 0; new = 0; slow = 0; fold = 0; iters3 = 0
    for k in range(owner.shape[0]):
        i = owner[k]; j = neighbours[k]
        dx = minimum_image(kin[i, 0] - kin[j, 0], lx, px)
        dy = minimum_image(kin[i, 1] - kin[j, 1], ly, py)
        dz = minimum_image(kin[i, 2] - kin[j, 2], lz, pz)
        ri = kin[i, 3]; rj = kin[j, 3]
        xi = ri + rj - np.sqrt(dx * dx + dy * dy + dz * dz)
        r_eff = ri * rj / (ri + rj)
        fl = flags[k]
        if fl & FLAG_NECK:
            if _neck_breaks(xi, r_eff, c):
                continue
        elif xi >= 0.0:
            new += 1
            continue
        else:
            continue
        necks += 1
        a, s, ok = _jkr_radius_two_steps(xi, r_eff, c, radius_jkr[k])
        if ok == 0.0:
            slow += 1
    return necks, new, slow

at = float(sys.argv[1])
sim = _run_state(Path("/work/main/runs/reference_full_g05_s1/layers/g0.5_s1"), at, 1)
sim.step(0); sim._ensure_list()
lst, p = sim._list, sim._p
per = sim._box.periodic; L = sim._box.lengths
necks, new, slow = count(p.kinematics, lst.owner, lst.neighbours, lst.flags, lst.radius_jkr, sim._prm,
                         int(per[0]), int(per[1]), int(per[2]), L[0], L[1], L[2])
print(json.dumps({"at": at, "listed": int(lst.neighbours.size), "necks": int(necks), "new_necks": int(new),
                  "two_steps_not_enough": int(slow), "fallback_share_of_listed": round((new + slow) / lst.neighbours.size, 5)}))
