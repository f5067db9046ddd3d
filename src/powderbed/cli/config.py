"""`powderbed config`: print a complete commented scenario config, or check one."""

from __future__ import annotations

import click

from powderbed.config import PRESETS, load_config, preset
from powderbed.errors import reported_errors


@click.group("config")
def config() -> None:
    """Scenario config files: print a starting point, check a file."""


@config.command("show")
@click.argument("source", required=False)
@click.option("--preset", "preset_name", type=click.Choice(list(PRESETS)),
              help="Print this preset (default: reference).")
def show(source: str | None, preset_name: str | None) -> None:
    """Print a complete commented config (TOML): a preset, or SOURCE (a config file) with every default filled in.

    Example: powderbed config show --preset quick > run.toml
    """
    if source is not None and preset_name is not None:
        raise click.UsageError("give either SOURCE or --preset, not both")
    with reported_errors():
        cfg = load_config(source) if source is not None else preset(preset_name or "reference")
    click.echo(cfg.to_toml(), nl=False)


@config.command("check")
@click.argument("source")
def check(source: str) -> None:
    """Validate SOURCE (a config file or preset name); print what the run will be."""
    with reported_errors():
        cfg = load_config(source)
    g, p = cfg.geometry, cfg.powder
    click.echo(f"{source}: valid. L = {g.length_mm} mm, W = {g.width_mm} mm, gap {g.gap_um} um, "
               f"{p.solid_volume_mm3} mm^3 of powder, gamma = {cfg.material.surface_energy_mJ_m2} mJ/m^2, "
               f"seed {cfg.seed}; blade reaches x = L at t = {cfg.spreading_end_s():g} s, run ends at "
               f"{cfg.phases.end_time_s:g} s; default dt <= {cfg.default_time_step():.3g} s")
    from powderbed.backends import check_machine
    from powderbed.config import ConfigError

    try:
        check_machine(cfg)
    except ConfigError as exc:  # valid, but not runnable on this machine as it stands
        click.echo(f"Warning: {exc}", err=True)
