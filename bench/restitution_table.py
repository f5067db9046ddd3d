"""Head-on restitution at the run's default time step against the force law's ODE (issue 17).

    python bench/restitution_table.py [--phases 16] [--dt-factor 1] [--uncapped]

For equal pairs of diameter 12, 24, 37, 56 and 79 um meeting at 1, 10 and 100 mm/s, the
engine's coefficient of normal restitution at dt = 0.2 t_R of the default PSD's smallest
particle (6 um radius: the dt every particle of a default run sees) over ``--phases``
impact phases (the initial gap shifted by fractions of one step's approach), against a
DOP853 integration (rtol 1e-11) of SPEC 2.1. One JSON line per case: the ODE value, the
engine's min / max over phases, the largest relative error, the dashpot cap's share
(c dt / m_eff of the pair at its largest overlap, against NORMAL_DAMPING_RATE_LIMIT).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
from scipy.integrate import solve_ivp

from powderbed import Material
from powderbed.engine import Simulation
import powderbed.engine.laws as laws

BOX = dict(box_lo=(-1e-3, -1e-3, -1e-3), box_hi=(1e-3, 1e-3, 1e-3), periodic=(False, False, False),
           gravity=(0.0, 0.0, 0.0), threads=1)
DIAMETERS_UM = (12, 24, 37, 56, 79)
SPEEDS = (1e-3, 1e-2, 1e-1)


def ode(material: Material, radius: float, speed: float) -> tuple[float, float]:
    """(restitution, largest overlap (m)) of SPEC 2.1 for a head-on equal pair."""
    rho_h = 4 / 3 * material.effective_modulus * math.sqrt(radius / 2)
    m_eff = material.particle_mass(radius) / 2
    a_n = material.normal_dissipation

    def rhs(_, y):
        xi, rate = y
        f = max(0.0, rho_h * math.sqrt(max(xi, 0.0)) * (xi + 1.5 * a_n * rate))
        return [rate, -f / m_eff]

    def separated(_, y):
        return y[0]

    separated.terminal, separated.direction = True, -1
    t_c = material.hertz_contact_time(radius, radius, speed)
    sol = solve_ivp(rhs, (0, 20 * t_c), [0.0, speed], method="DOP853", rtol=1e-11, atol=1e-20,
                    events=separated, first_step=1e-6 * t_c, dense_output=False)
    return -sol.y_events[0][0][1] / speed, float(sol.y[0].max())


def engine(material: Material, radius: float, speed: float, dt: float, phase: float) -> float:
    sim = Simulation(material, dt=dt, **BOX)
    gap = (1.0 + phase) * speed * dt  # reached between steps 1 and 2, at a phase within the step
    sim.add_particles([[-radius - gap / 2, 0, 0], [radius + gap / 2, 0, 0]], [radius, radius],
                      velocities=[[speed / 2, 0, 0], [-speed / 2, 0, 0]])
    sim.run(3 * material.hertz_contact_time(radius, radius, speed) + 4 * dt)
    v = sim.velocities[:, 0]
    return (v[1] - v[0]) / speed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--phases", type=int, default=16)
    parser.add_argument("--dt-factor", type=float, default=1.0, help="dt = this x the default")
    parser.add_argument("--uncapped", action="store_true", help="no dashpot cap (the engine before issue 17)")
    args = parser.parse_args()
    if args.uncapped:
        laws.NORMAL_DAMPING_RATE_LIMIT = laws.TANGENTIAL_DAMPING_RATE_LIMIT = math.inf
    mat = Material()
    dt = args.dt_factor * mat.default_time_step(6e-6)
    for d in DIAMETERS_UM:
        radius = d * 0.5e-6
        for speed in SPEEDS:
            e_ode, xi_max = ode(mat, radius, speed)
            values = [engine(mat, radius, speed, dt, k / args.phases) for k in range(args.phases)]
            m_eff = mat.particle_mass(radius) / 2
            c_max = 2 * mat.normal_dissipation * mat.effective_modulus * math.sqrt(radius / 2 * xi_max)
            err = [v / e_ode - 1 for v in values]
            print(json.dumps({"diameter_um": d, "speed_m_s": speed, "dt_s": dt, "capped": not args.uncapped,
                              "restitution_ode": e_ode, "restitution_min": min(values),
                              "restitution_max": max(values), "error_min": min(err), "error_max": max(err),
                              "max_abs_error": max(abs(e) for e in err),
                              "damping_rate_at_max_overlap": c_max * dt / m_eff,
                              "damping_rate_limit": laws.NORMAL_DAMPING_RATE_LIMIT}), flush=True)


if __name__ == "__main__":
    main()
