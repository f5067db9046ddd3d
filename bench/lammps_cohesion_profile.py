"""Where a cohesive LAMMPS step goes: the backend's deck on one window of a spreading run, with parts removed.

    python bench/lammps_cohesion_profile.py LAYER_DIR [--at 0.4] [--steps 300] [--ranks 1] [-o results.jsonl]

LAYER_DIR is a cohesive layer of a reference-scale run with snapshots (as for
bench/spreading_throughput.py, whose window set-up this reuses), e.g.
``runs/reference_w025_s1/layers/g0.5_s1``. The deck runs ``--steps`` steps from the run's state at
``--at`` s in these variants, one after the other, printing one JSON line each (particle-steps/s,
loop wall time, LAMMPS's timing breakdown):

- ``deck``: the backend's deck as it is;
- ``walls_all_atoms``: the walls' van der Waals variables evaluated for every atom (the deck before
  its dynamic near-wall groups);
- ``no_wall_vdw``: without the walls' van der Waals fixes;
- ``no_pair_vdw``: without the lepton/sphere overlay (granular jkr alone between particles);
- ``jkr_only``: neither (what is left: jkr, the granular walls, integration);
- ``trivial_overlay``: the overlay with the expression ``1e-30*r*radi*radj`` instead of SPEC 2.4's
  (the same variables, next to no arithmetic): what lepton/sphere's machinery costs;
- ``zero_overlay``: ``pair_style hybrid/overlay granular zero`` with a 1 nm cutoff, a second
  sub-style that computes nothing: what the hybrid wrapper costs.

The removed parts are physics, so only the deck's rate is a result; the others say what each part costs.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import spreading_throughput as st  # noqa: E402

from powderbed.config import load_config  # noqa: E402
from powderbed.lammps import deck as deck_module  # noqa: E402
from powderbed.scenarios.spreading import generate_powder, time_step  # noqa: E402

VARIANTS = ("deck", "walls_all_atoms", "no_wall_vdw", "no_pair_vdw", "jkr_only", "trivial_overlay", "zero_overlay")
#: the lepton/sphere expression of ``trivial_overlay``: SPEC's variables, a negligible force
TRIVIAL_EXPRESSION = "1e-30*r*radi*radj"


def _without(deck: str, wall_vdw: bool, pair_vdw: bool) -> str:
    """The deck less the walls' van der Waals fixes and/or the lepton/sphere overlay."""
    lines = []
    for line in deck.splitlines():
        if not wall_vdw and line.startswith("fix vdw_"):
            continue
        if not pair_vdw:
            if line.startswith("pair_style hybrid/overlay"):
                line = "pair_style granular"
            elif line.startswith("pair_coeff") and "lepton/sphere" in line:
                continue
            elif line.startswith("pair_coeff") and " granular " in line:
                line = line.replace(" granular ", " ", 1)
        lines.append(line)
    return "\n".join(lines) + "\n"


def _overlay_replaced(deck: str, variant: str) -> str:
    """The deck with the lepton/sphere overlay's expression trivial, or the overlay replaced by `zero`."""
    lines = []
    for line in deck.splitlines():
        if variant == "trivial_overlay" and line.startswith("pair_coeff") and "lepton/sphere" in line:
            line = re.sub(r'lepton/sphere "[^"]*"', f'lepton/sphere "{TRIVIAL_EXPRESSION}"', line)
        elif variant == "zero_overlay":
            if line.startswith("pair_style hybrid/overlay"):
                line = "pair_style hybrid/overlay granular zero 1e-9"
            elif line.startswith("pair_coeff") and "lepton/sphere" in line:
                line = " ".join(line.split()[:3]) + " zero"
        lines.append(line)
    return "\n".join(lines) + "\n"


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("layer_dir", type=Path)
    ap.add_argument("--at", type=float, default=0.4, help="window start (s), default 0.4")
    ap.add_argument("--steps", type=int, default=300, help="steps per variant (default 300)")
    ap.add_argument("--ranks", type=int, default=1, help="MPI ranks (default 1)")
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("-o", "--output", type=Path, help="also append the JSON lines to this file")
    args = ap.parse_args(argv)
    cfg = load_config(args.layer_dir / "config.toml")
    if cfg.material.surface_energy_mJ_m2 == 0:
        ap.error(f"{args.layer_dir} is a layer without cohesion: give a cohesive one")
    radii0, _ = generate_powder(cfg, np.random.default_rng(cfg.seed))
    dt = time_step(cfg, radii0)
    *state, step = st.window_state(cfg, args.layer_dir, st._snapshots(args.layer_dir), args.at, dt, 1)
    build, wall_vdw = deck_module.build_deck, deck_module.wall_vdw_commands
    lines = []
    try:
        for variant in args.variants:
            deck_module.wall_vdw_commands = (
                (lambda *a, max_radius=None: wall_vdw(*a)) if variant == "walls_all_atoms" else wall_vdw)
            keep_walls = variant in ("deck", "walls_all_atoms", "no_pair_vdw", "trivial_overlay", "zero_overlay")
            keep_pair = variant in ("deck", "walls_all_atoms", "no_wall_vdw", "trivial_overlay", "zero_overlay")
            st.build_deck = lambda *a, variant=variant, **k: _overlay_replaced(
                _without(build(*a, **k), keep_walls, keep_pair), variant)
            r = st.lammps_window(cfg, state, dt, step, args.steps, args.ranks)
            record = {"layer": str(args.layer_dir), "window_start_s": args.at, "steps": args.steps,
                      "ranks": args.ranks, "variant": variant, "particle_steps_per_s": r["particle_steps_per_s"],
                      "loop_wall_s": r["wall_s"], "n_particles": r["n_particles"], "time_share": r["time_share"],
                      "kinetic_energy_J": r["kinetic_energy_J"]}
            lines.append(record)
            print(json.dumps(record), flush=True)
            if args.output:
                with args.output.open("a") as f:
                    f.write(json.dumps(record) + "\n")
    finally:
        deck_module.wall_vdw_commands, st.build_deck = wall_vdw, build
    return lines


if __name__ == "__main__":
    main()
