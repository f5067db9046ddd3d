"""`powderbed demo`: a small engine demonstration — powder poured onto a floor."""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np


@click.command("demo")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Directory for the final configuration (final.h5).")
@click.option("--particles", type=click.IntRange(min=10, max=20000), default=300, show_default=True,
              help="Number of particles from the default PSD (SPEC.md 1).")
@click.option("--duration-ms", type=click.FloatRange(min=0.0, min_open=True), default=8.0, show_default=True,
              help="Simulated time (ms).")
@click.option("--surface-energy-mJ-m2", "gamma_mj", type=click.FloatRange(min=0.0), default=0.1, show_default=True,
              help="Surface energy gamma (mJ/m^2); 0 switches cohesion off.")
@click.option("--seed", type=int, default=1, show_default=True, help="Seed of the particle sizes and positions.")
def demo(out_dir: Path, particles: int, duration_ms: float, gamma_mj: float, seed: int) -> None:
    """Pour PARTICLES default-PSD spheres onto a floor (periodic in x and y) and write final.h5.

    \b
    Example:
      powderbed demo -o runs/demo
    """
    from powderbed import Material
    from powderbed.engine import PlaneWall, Simulation
    from powderbed.errors import reported_errors
    from powderbed.io import write_frame
    from powderbed.psd import LogNormalPSD
    from powderbed.scenarios.generation import place_without_overlap

    with reported_errors():
        out_dir.mkdir(parents=True, exist_ok=True)  # a bad output path fails before the run, not after it
    rng = np.random.default_rng(seed)
    psd = LogNormalPSD.from_percentiles(24e-6, 37e-6, 56e-6, d_min=12e-6, d_max=79e-6)
    radii = psd.sample(particles, rng) / 2
    side = 3.26e-3 * (particles / 20000) ** 0.5  # the engine benchmark's bed, 3-4 layers deep
    side = max(side, 6 * float(radii.max()) + 1e-4)
    height = 4.0 / 3.0 * np.pi * np.sum(radii**3) / (0.3 * side * side)  # start at solid fraction 0.3
    lo, hi = np.zeros(3), np.array([side, side, height])
    material = Material(surface_energy=gamma_mj * 1e-3)
    sim = Simulation(material, box_lo=lo, box_hi=hi, periodic=(True, True, False))
    sim.add_wall(PlaneWall(z=0.0))
    sim.add_particles(place_without_overlap(radii, lo, hi, rng), radii)
    report = sim.time_step_report()
    click.echo(f"{particles} particles, box {side * 1e3:.3f} mm square, gamma = {gamma_mj:g} mJ/m^2, "
               f"dt = {sim.dt:.3g} s ({report['dt_over_rayleigh']:.2f} x Rayleigh time, "
               f"{report['dt_over_hertz_contact']:.3f} x Hertz contact time at 0.1 m/s)")
    n_steps = int(round(duration_ms * 1e-3 / sim.dt))
    start = time.perf_counter()

    def progress(s) -> None:
        click.echo(f"  t = {s.time * 1e3:6.3f} ms  step {s.step_count:7d}/{n_steps}  "
                   f"kinetic energy {s.kinetic_energy():.3e} J  contacts/particle {s.contacts_per_particle():.2f}  "
                   f"({time.perf_counter() - start:.1f} s)")

    sim.step(n_steps, callback=progress, callback_every=max(1, -(-n_steps // 8)))
    frame = sim.to_frame(metadata={"command": "powderbed demo", "seed": seed})
    with reported_errors():
        path = write_frame(frame, out_dir / "final.h5")
    heights = sim.positions[:, 2] + sim.radii
    click.echo(f"bed height {heights.max() * 1e6:.1f} um (top of the highest particle); "
               f"{n_steps * particles / (time.perf_counter() - start):.3g} particle-steps/s")
    click.echo(f"final configuration written to {path}")
