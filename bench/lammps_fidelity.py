"""How closely the LAMMPS backend reproduces the native engine's contact physics (issue 16), one JSON line per number.

    python bench/lammps_fidelity.py restitution [--dt resolved production production/8]
    python bench/lammps_fidelity.py vdw
    python bench/lammps_fidelity.py jkr [--gamma 1e-4]
    python bench/lammps_fidelity.py timing BED.npz [--steps 2000] [--tolerances inf 0.12 0.06 0.03 0.015]

restitution: head-on pairs of diameters 12-79 um (equal, mixed, and at the edges of the smallest
class, the worst case of the damping classes) and spheres on the floor, at 1, 10, 100 mm/s, in
LAMMPS (powderbed.lammps.probe, the spreading deck's contact commands) and in the native engine
(powderbed.engine.Simulation, measured at run time), at the same dt: "resolved" (t_c / 2000),
"production" (0.2 Rayleigh times of the smallest particle of the PSD, the scenario's rule) and
production/8.
vdw: the force at several gaps, LAMMPS and native, against SPEC 2.4.
jkr: a 37 um pair pulled apart at 0.1 mm/s (displacement-controlled: spheres 1e8 times denser)
from 1.5 x SPEC's equilibrium overlap (pull-off force =
largest attraction, break distance = gap where the neck lets go) and the largest approach speed
at which it sticks, both engines.
timing: a settled bed (bench/settled_bed.py) in LAMMPS with the radius classes of each tolerance.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from powderbed import Material
from powderbed.engine import PlaneWall, Simulation
from powderbed.lammps.model import radius_classes
from powderbed.lammps.probe import force, head_on, run_probe

#: the default PSD's radius range (m): diameters 12-79 um
R_MIN, R_MAX = 6e-6, 39.5e-6
SPEEDS = (1e-3, 1e-2, 1e-1)
BOX = dict(box_lo=(-1e-3, -1e-3, -1e-3), box_hi=(1e-3, 1e-3, 1e-3), periodic=(False, False, False),
           gravity=(0.0, 0.0, 0.0))


def emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def production_dt(material: Material) -> float:
    """The scenario's default dt for the default PSD: numerics.rayleigh_fraction x t_R(R_min)."""
    from powderbed.config import preset

    cfg = preset("quick")
    return cfg.numerics.rayleigh_fraction * material.rayleigh_time(R_MIN) if cfg.numerics.dt_s is None \
        else cfg.numerics.dt_s


def native_head_on(material: Material, r1: float, r2: float | None, speed: float, dt: float, duration: float,
                   gap: float) -> tuple[float, float]:
    """(final gap, final relative normal velocity) of the native engine's head-on impact (as probe.head_on)."""
    sim = Simulation(material, dt=dt, threads=1, **BOX)
    if r2 is None:
        sim.add_wall(PlaneWall(z=0.0))
        sim.add_particles([[0.0, 0.0, r1 + gap]], [r1], velocities=[[0.0, 0.0, -speed]])
    else:
        m1, m2 = material.particle_mass(r1), material.particle_mass(r2)
        sim.add_particles([[-r1, 0, 0], [r2 + gap, 0, 0]], [r1, r2],
                          velocities=[[speed * m2 / (m1 + m2), 0, 0], [-speed * m1 / (m1 + m2), 0, 0]])
    sim.step(max(1, math.ceil(duration / dt)))
    if r2 is None:
        return float(sim.positions[0, 2] - r1), float(sim.velocities[0, 2])
    x, v = sim.positions[:, 0], sim.velocities[:, 0]
    return float(x[1] - x[0] - r1 - r2), float(v[1] - v[0])


def restitution_cases(classes) -> list[tuple[str, float, float | None]]:
    lo, hi = classes.bounds(1)
    cases = [(f"{2 * r * 1e6:.0f}+{2 * r * 1e6:.0f}", r, r) for r in (6e-6, 12e-6, 18.5e-6, 28e-6, 39.5e-6)]
    cases += [("12+79", 6e-6, 39.5e-6), ("24+56", 12e-6, 28e-6)]
    cases += [("class-1 low edge pair", lo, lo), ("class-1 high edge pair", hi * (1 - 1e-9), hi * (1 - 1e-9))]
    cases += [(f"{2 * r * 1e6:.0f}+wall", r, None) for r in (6e-6, 18.5e-6, 39.5e-6)]
    return cases


def restitution(args) -> None:
    material = Material()
    classes = radius_classes(material, R_MIN, R_MAX)
    emit({"what": "classes", "types": classes.n, "wall_groups": len(classes.wall_groups),
          "edges_um": [round(e * 1e6, 4) for e in classes.edges]})
    dt_prod = production_dt(material)
    for name, r1, r2 in restitution_cases(classes):
        for speed in SPEEDS:
            t_c = material.hertz_contact_time(r1, r2 or 0.0, speed)
            for label in args.dt:
                dt = {"resolved": t_c / 2000, "production": dt_prod, "production/8": dt_prod / 8}[label]
                duration, gap = 3 * t_c, 1e-12
                rows = head_on(material, classes, r1, r2, speed, dt, duration, gap,
                               every=max(1, math.ceil(duration / dt)))
                native_gap, native_v = native_head_on(material, r1, r2, speed, dt, duration, gap)
                e_lammps, e_native = rows[-1, 2] / speed, native_v / speed
                emit({"what": "restitution", "case": name, "speed_m_s": speed, "dt_label": label, "dt_s": dt,
                      "steps_per_contact": t_c / dt, "e_native": e_native, "e_lammps": e_lammps,
                      "rel_diff": e_lammps / e_native - 1 if e_native else math.nan,
                      "separated": bool(rows[-1, 1] > 0 and native_gap > 0)})


def native_force(material: Material, r1: float, r2: float | None, gap: float) -> float:
    """Attraction of the native engine at rest at `gap` (from the velocity after one 1e-11 s step)."""
    sim = Simulation(material, dt=1e-11, threads=1, **BOX)
    if r2 is None:
        sim.add_wall(PlaneWall(z=0.0))
        sim.add_particles([[0, 0, r1 + gap]], [r1])
        sim.step(1)
        return float(-sim.masses[0] * sim.velocities[0, 2] / sim.dt)
    sim.add_particles([[-r1, 0, 0], [r2 + gap, 0, 0]], [r1, r2])
    sim.step(1)
    return float(sim.masses[0] * sim.velocities[0, 0] / sim.dt)


def vdw(args) -> None:
    material = Material(surface_energy=args.gamma)
    classes = radius_classes(material, R_MIN, R_MAX)
    pairs = [("37+37 (one class)", 18.5e-6, 18.5e-6), ("12.02+12.04 (one class)", 6.01e-6, 6.02e-6),
             ("12+79 (across)", 6e-6, 39.5e-6), ("24+56 (across)", 12e-6, 28e-6), ("20+wall", 10e-6, None)]
    for name, r1, r2 in pairs:
        r_eff = r1 if r2 is None else r1 * r2 / (r1 + r2)
        for gap in (1e-10, 1e-9, 1e-8, 1e-7, 5e-7, 0.99e-6):
            spec = material.hamaker_constant * r_eff / (6 * (gap + material.vdw_min_distance) ** 2)
            f_lammps = force(material, classes, r1, r2, gap)
            f_native = native_force(material, r1, r2, gap)
            emit({"what": "vdw", "case": name, "gap_m": gap, "spec_N": spec, "lammps_N": f_lammps,
                  "native_N": f_native, "lammps_rel_err": f_lammps / spec - 1, "native_rel_err": f_native / spec - 1})


def _pull_native(material: Material, r: float, overlap: float, speed: float, dt: float, steps: int) -> np.ndarray:
    sim = Simulation(material, dt=dt, threads=1, **BOX)
    sim.add_particles([[-r, 0, 0], [r - overlap, 0, 0]], [r, r], velocities=[[-speed / 2, 0, 0], [speed / 2, 0, 0]])
    m = sim.masses[1]
    rows = []
    previous = sim.velocities[1, 0]
    for _ in range(steps):
        sim.step(1)
        v = sim.velocities[1, 0]
        x = sim.positions[:, 0]
        rows.append((x[1] - x[0] - 2 * r, -m * (v - previous) / dt))  # attraction > 0
        previous = v
    return np.array(rows)


def _pull_lammps(material: Material, classes, r: float, overlap: float, speed: float, dt: float,
                 steps: int) -> np.ndarray:
    positions = [[1e-4, 1e-4, 1e-4], [1e-4 + 2 * r - overlap, 1e-4, 1e-4]]
    rows = run_probe(material, classes, [r, r], positions, [[-speed / 2, 0, 0], [speed / 2, 0, 0]],
                     [f"x[2]-x[1]-{2 * r!r}", "-fx[2]"], dt, steps)
    return rows[:, 1:]


def _pull_summary(rows: np.ndarray) -> dict:
    gap, pull = rows[:, 0], rows[:, 1]
    drops = np.flatnonzero((pull[1:] < 0.5 * pull[:-1]) & (gap[1:] > 0))
    k = int(drops[0]) if drops.size else -1
    return {"pull_off_N": float(pull.max()), "gap_at_pull_off_m": float(gap[np.argmax(pull)]),
            "break_gap_m": float(gap[k]) if k >= 0 else math.nan,
            "force_before_break_N": float(pull[k]) if k >= 0 else math.nan}


def spec_equilibrium_overlap(material: Material, r_eff: float) -> float:
    """Overlap (m) where SPEC 2.1 + 2.3 + 2.4 balance for a pair at rest (Hertz = JKR adhesion + 4 pi gamma R*)."""
    from scipy.optimize import brentq

    e_star, gamma = material.effective_modulus, material.surface_energy

    def radius(xi):
        return brentq(lambda a: a * a / r_eff - math.sqrt(4 * math.pi * a * gamma / e_star) - xi, 1e-12, 1e-3,
                      xtol=1e-22)

    def net(xi):
        return (4 / 3 * e_star * math.sqrt(r_eff) * xi**1.5 - 4 * math.sqrt(math.pi * radius(xi) ** 3 * gamma * e_star)
                - 4 * math.pi * gamma * r_eff)
    return brentq(net, 1e-12, 1e-4, xtol=1e-20)


def _sticks(final_gap: float, material: Material) -> bool:
    return final_gap < material.vdw_max_distance


def _sticking_speed(stuck, low: float = 1e-4, high: float = 1.0, iterations: int = 12) -> float:
    """Largest approach speed (m/s) for which stuck(speed) holds, by bisection in log speed."""
    for _ in range(iterations):
        mid = math.sqrt(low * high)
        low, high = (mid, high) if stuck(mid) else (low, mid)
    return math.sqrt(low * high)


def jkr(args) -> None:
    material = Material(surface_energy=args.gamma)
    classes = radius_classes(material, R_MIN, R_MAX)
    r = 18.5e-6
    r_eff, e_star, gamma = r / 2, material.effective_modulus, args.gamma
    a0 = (9 * math.pi * gamma * r_eff**2 / e_star) ** (1 / 3)
    xi_t = 0.5 * 6 ** (-1 / 3) * a0**2 / r_eff
    emit({"what": "jkr-reference", "gamma": gamma, "pi_gamma_r_eff_N": math.pi * gamma * r_eff, "spec_xi_t_m": xi_t,
          "lammps_break_distance_formula_m": (3 * math.pi**2 * gamma**2 * r_eff / (16 * e_star**2)) ** (1 / 3)})
    # displacement-controlled pull: spheres 1e8 times denser keep their speed (forces stay those of the
    # law; both engines' damping is independent of the density), slow enough that the damping term
    # 1.5 A_n v is 1 % of the equilibrium overlap
    heavy = dataclasses.replace(material, density=1e8 * material.density)
    heavy_classes = radius_classes(heavy, R_MIN, R_MAX)
    overlap, speed, dt = 1.5 * spec_equilibrium_overlap(material, r_eff), 1e-4, 2e-7
    steps = math.ceil((overlap + 2 * xi_t) / speed / dt)
    for engine, rows in (("native", _pull_native(heavy, r, overlap, speed, dt, steps)),
                         ("lammps", _pull_lammps(heavy, heavy_classes, r, overlap, speed, dt, steps))):
        summary = _pull_summary(rows)
        emit({"what": "jkr-pull", "engine": engine, "pull_speed_m_s": speed, "dt_s": dt, "start_overlap_m": overlap,
              **summary, "pull_off_over_pi_gamma_r_eff": summary["pull_off_N"] / (math.pi * gamma * r_eff),
              "break_gap_over_spec_xi_t": summary["break_gap_m"] / xi_t})
    if args.pull_only:
        return
    gap0 = 2e-9

    def native_stuck(v: float) -> bool:
        t_c = material.hertz_contact_time(r, r, v)
        dt_s = t_c / 500
        final_gap, _ = native_head_on(material, r, r, v, dt_s, 20 * t_c, gap0)
        return _sticks(final_gap, material)

    def lammps_stuck(v: float) -> bool:
        t_c = material.hertz_contact_time(r, r, v)
        dt_s = t_c / 500
        rows = head_on(material, classes, r, r, v, dt_s, 20 * t_c, gap0, every=10**9)
        return _sticks(float(rows[-1, 1]), material)

    for engine, stuck in (("native", native_stuck), ("lammps", lammps_stuck)):
        start = time.perf_counter()
        emit({"what": "jkr-sticking", "engine": engine, "sticking_speed_m_s": _sticking_speed(stuck),
              "criterion": "gap < D_max after 20 contact times, dt = t_c/500, start 2 nm apart",
              "wall_s": time.perf_counter() - start})


def timing(args) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from peer_lammps import load_bed, run_lammps_bed

    bed = load_bed(args.bed)
    for cohesive in (False, True):
        for tolerance in args.tolerances:
            result = run_lammps_bed(bed["positions"], bed["radii"], bed["box_lo"], bed["box_hi"], Material(),
                                    args.dt, args.steps, cohesive, ranks=1, damping_tolerance=tolerance)
            emit({"what": "timing", "tolerance": tolerance, **result})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("restitution")
    p.add_argument("--dt", nargs="+", default=["resolved", "production", "production/8"],
                   choices=["resolved", "production", "production/8"])
    p.set_defaults(run=restitution)
    p = sub.add_parser("vdw")
    p.add_argument("--gamma", type=float, default=1e-4, help="surface energy (J/m^2)")
    p.set_defaults(run=vdw)
    p = sub.add_parser("jkr")
    p.add_argument("--gamma", type=float, default=1e-4, help="surface energy (J/m^2)")
    p.add_argument("--pull-only", action="store_true", help="skip the sticking-speed bisection")
    p.set_defaults(run=jkr)
    p = sub.add_parser("timing")
    p.add_argument("bed", help=".npz with positions, radii, box_lo, box_hi (bench/settled_bed.py)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--dt", type=float, default=2e-7)
    p.add_argument("--tolerances", type=float, nargs="+", default=[math.inf, 0.12, 0.06, 0.03, 0.015])
    p.set_defaults(run=timing)
    args = parser.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
