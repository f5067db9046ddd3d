"""Probe: the vectorised cohesive pair loop against a copy of itself and a copy whose contact law drops the
tangential spring's rescale (projection only: a physics change, timed only to size it), in turns, one process.

    ROUNDS=9 python rescale_vectorised.py T THREADS     (from the project root, with the venv)

The copies are built from the engine's source text when the probe runs (``forces._cohesive_blocks``,
``forces.cohesive_contact_force``, ``laws.contact_force``), so they follow the engine.
"""
import os
import sys
from pathlib import Path

ROOT = Path("/work/main")
laws = (ROOT / "src/powderbed/engine/laws.py").read_text()
forces = (ROOT / "src/powderbed/engine/forces.py").read_text()
cf = laws[laws.index('@njit(cache=True, inline="always")\ndef contact_force('):
          laws.index('@njit(cache=True, inline="always")\ndef _in_tangent_plane')]
RESCALE = '''            if s_n2 > 1e-16 * s_old2 and s_new2 > 0.0:
                q = s_n2 / s_new2
                scale = 1.0 + 0.5 * q if q < 1e-8 else math.sqrt(1.0 + q)
                sx *= scale
                sy *= scale
                sz *= scale'''
assert RESCALE in cf, "the engine's rescale changed: update this probe"
ccf = forces[forces.index('@njit(cache=True, fastmath=FAST, error_model="numpy", forceinline=True)\ndef cohesive_contact_force('):
             forces.index('@njit(cache=True, fastmath=FAST)\ndef _cohesive_pair(')]
cb = forces[forces.index('@njit(cache=True, parallel=True, fastmath=FAST, error_model="numpy")\ndef _cohesive_blocks('):
            forces.index('@njit(cache=True, fastmath=FAST, inline="always")\ndef _pair_rows(')]

parts = ['''
import json, time, statistics, math
sys.path.insert(0, str(ROOT / "bench"))
import numpy as np, numba
from numba import njit, prange
from engine_kernels import _run_state
from powderbed.engine.laws import *
from powderbed.engine.laws import _jkr_radius, _jkr_radius_two_steps, _neck_breaks
from powderbed.engine.forces import _block_end, _scatter_block, _cohesive_pair, _cohesive_blocks
from powderbed.engine.neighbours import minimum_image
FAST = False
''']
for tag, law in (("copy", cf), ("norescale", cf.replace(RESCALE, "            pass  # no rescale (a probe)"))):
    parts.append(law.replace("def contact_force(", f"def contact_force_{tag}(").replace("cache=True, ", ""))
    parts.append(ccf.replace("def cohesive_contact_force(", f"def cohesive_contact_force_{tag}(")
                 .replace("cache=True, ", "").replace("return contact_force(", f"return contact_force_{tag}("))
    parts.append(cb.replace("def _cohesive_blocks(", f"def _cohesive_blocks_{tag}(").replace("cache=True, ", "")
                 .replace("= cohesive_contact_force(", f"= cohesive_contact_force_{tag}("))
parts.append('''
@njit
def rep(k, f_id, args):
    for _ in range(k):
        if f_id == 0:
            _cohesive_blocks(*args)
        elif f_id == 1:
            _cohesive_blocks_copy(*args)
        else:
            _cohesive_blocks_norescale(*args)

at = float(sys.argv[1]); threads = int(sys.argv[2])
sim = _run_state(ROOT / "runs/reference_full_g05_s1/layers/g0.5_s1", at, threads)
sim.step(0); sim._ensure_list(); numba.set_num_threads(threads)
lst, p = sim._list, sim._p
per = sim._box.periodic; L = sim._box.lengths
args = (p.kinematics, lst.row_start, lst.neighbours, lst.owner, lst.spring, lst.flags, lst.radius_jkr, lst.bounds, lst.buf,
        lst.scratch, sim._prm, lst.reach, sim.dt, int(per[0]), int(per[1]), int(per[2]), L[0], L[1], L[2],
        sim.max_overlap_fraction, np.zeros(lst.bounds.size - 1))
state = [lst.spring, lst.flags, lst.radius_jkr, lst.buf]
saved = [a.copy() for a in state]
def restore():
    for a, s in zip(state, saved): a[...] = s
for f in range(3):
    restore(); rep(1, f, args)
res = {0: [], 1: [], 2: []}
for r in range(int(os.environ.get("ROUNDS", "9"))):
    for f in range(3):
        restore(); t = time.perf_counter(); rep(20, f, args); res[f].append((time.perf_counter() - t) / 20)
restore()
n = int(lst.neighbours.size)
names = {0: "engine", 1: "copy", 2: "no_rescale"}
print(json.dumps({"at": at, "threads": threads, "listed": n,
                  **{names[f] + "_min_ns_per_pair": round(min(v) / n * 1e9, 2) for f, v in res.items()},
                  **{names[f] + "_median_ns_per_pair": round(statistics.median(v) / n * 1e9, 2) for f, v in res.items()}}))
''')
exec(compile("\n".join(parts), "rescale_vectorised_generated", "exec"))
