"""`powderbed simulate`: run the blade-spreading scenario into a run directory."""

from __future__ import annotations

import tomllib
from pathlib import Path

import click

from powderbed.config import PRESETS, load_config, preset


def _parse_override(text: str) -> tuple[str, object]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise click.BadParameter(f"'{text}' is not KEY=VALUE (e.g. material.surface_energy_mJ_m2=0.25)",
                                 param_hint="--set")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # a bare word: a string
    return key.strip(), parsed


@click.command("simulate")
@click.argument("config_source", metavar="[CONFIG]", required=False)
@click.option("--preset", "preset_name", type=click.Choice(list(PRESETS)), help="Use a preset instead of CONFIG.")
@click.option("-o", "--output", "run_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Run directory to create (outputs, log, checkpoints).")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Continue the run in this directory from its last checkpoint.")
@click.option("--force", is_flag=True, help="Overwrite a finished or unfinished run in the output directory.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a config key, e.g. --set material.surface_energy_mJ_m2=0.25 (repeatable).")
@click.option("--engine", type=click.Choice(["native", "lammps"]), default="native", show_default=True,
              help="DEM engine: powderbed's own or LAMMPS.")
@click.option("--ranks", type=click.IntRange(min=1), default=1, show_default=True,
              help="MPI ranks (LAMMPS engine only).")
def simulate(config_source, preset_name, run_dir, resume_dir, force, overrides, engine, ranks) -> None:
    """Run the blade-spreading scenario (SPEC.md 3) from CONFIG (a TOML file or preset name).

    \b
    Examples:
      powderbed simulate --preset quick -o runs/quick
      powderbed simulate run.toml -o runs/a --set seed=2
      powderbed simulate --resume runs/a
    """
    from powderbed.backends import run_scenario
    from powderbed.errors import reported_errors
    from powderbed.scenarios.progress import RunProgress
    from powderbed.scenarios.spreading import RunInterrupted

    if resume_dir is not None:
        if config_source or preset_name or overrides or (run_dir and Path(run_dir) != resume_dir):
            raise click.UsageError("--resume RUN_DIR continues with the config stored there; "
                                   "give no CONFIG, --preset, --set or another -o")
        run_dir, cfg = resume_dir, None
    else:
        if run_dir is None:
            raise click.UsageError("give the run directory with -o RUN_DIR")
        if (config_source is None) == (preset_name is None):
            raise click.UsageError("give either CONFIG (a file or preset name) or --preset NAME")
        with reported_errors():
            cfg = load_config(config_source) if config_source is not None else preset(preset_name)
            if overrides:
                cfg = cfg.with_updates(dict(_parse_override(o) for o in overrides), source="--set")
    if ranks > 1 and engine != "lammps":
        raise click.UsageError("--ranks needs --engine lammps (the native engine uses threads: numerics.threads)")

    def interrupted(exc: KeyboardInterrupt) -> str:
        if isinstance(exc, RunInterrupted):
            return (f"Interrupted: checkpoint written to {exc.checkpoint}; continue with "
                    f"`powderbed simulate --resume {run_dir}`")
        return ("Interrupted before the first checkpoint; nothing to resume from "
                f"(`powderbed simulate --resume {run_dir}` starts again from t = 0).")

    with reported_errors(interrupted):
        with RunProgress(f"powderbed simulate -> {run_dir}") as progress:
            summary = run_scenario(cfg, run_dir, engine=engine, ranks=ranks, resume=resume_dir is not None,
                                   force=force, progress=progress)

    click.echo(f"Finished: {summary['n_particles']} particles in the domain, {summary['removed_count']} removed, "
               f"{summary['steps']} steps in {summary['wall_time_s']:.1f} s wall "
               f"({summary['particle_steps_per_s']:.3g} particle-steps/s).")
    click.echo(f"Results in {run_dir}: final.h5 (particles), "
               + ("final.vtu (ParaView), " if "final_vtk" in summary.get("files", {}) else "")
               + "summary.json, log.csv, config.toml")
