"""`powderbed repose`: the angle-of-repose scenario, one run or the calibration sweep (`--sweep`)."""

from __future__ import annotations

from pathlib import Path

import click

from powderbed.cli.simulate import _parse_override


@click.command("repose")
@click.argument("config_source", metavar="[CONFIG]", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", "run_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Run directory (one run) or sweep directory (--sweep) to create.")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False, path_type=Path),
              help="Continue the run in this directory from its last checkpoint.")
@click.option("--force", is_flag=True, help="Overwrite a finished or unfinished run (with --sweep: every point).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override a config key, e.g. --set material.rolling_friction=0.2 (repeatable).")
@click.option("--sweep", is_flag=True,
              help="Run the calibration grid of the config's [sweep] lists (mu x mu_r x gamma) into -o DIR; "
                   "finished points are skipped, unfinished ones resumed.")
def repose(config_source, run_dir, resume_dir, force, overrides, sweep) -> None:
    """Form a quasi-2D heap (powder released from a slot by two gates) and fit its angle of repose.

    CONFIG is a TOML file of repose keys (those it leaves out take their defaults; none: all
    defaults, a ~500-particle heap of the SPEC.md material). See docs/calibration.md.

    \b
    Examples:
      powderbed repose -o runs/heap --set material.rolling_friction=0.2
      powderbed repose --resume runs/heap
      powderbed repose --sweep -o runs/calibration --set "sweep.friction=[0.1, 0.5]"
    """
    from powderbed.errors import reported_errors
    from powderbed.scenarios.progress import RunProgress
    from powderbed.scenarios.repose import describe_angle, load_repose_config, run_repose
    from powderbed.scenarios.spreading import RunInterrupted

    if resume_dir is not None:
        if config_source or overrides or sweep or (run_dir and Path(run_dir) != resume_dir):
            raise click.UsageError("--resume RUN_DIR continues with the config stored there; "
                                   "give no CONFIG, --set, --sweep or another -o (a sweep resumes with --sweep -o DIR)")
        run_dir, cfg = resume_dir, None
    else:
        if run_dir is None:
            raise click.UsageError("give the output directory with -o DIR")
        with reported_errors():
            cfg = load_repose_config(config_source)
            if overrides:
                cfg = cfg.with_updates(dict(_parse_override(o) for o in overrides), source="--set")

    def interrupted(exc: KeyboardInterrupt) -> str:
        again = f"powderbed repose --sweep -o {run_dir} (same CONFIG and --set)" if sweep else \
            f"powderbed repose --resume {run_dir}"
        if isinstance(exc, RunInterrupted):
            return f"Interrupted: checkpoint written to {exc.checkpoint}; continue with `{again}`"
        return f"Interrupted before the first checkpoint; `{again}` starts that run again from t = 0."

    if sweep:
        from powderbed.scenarios.repose_sweep import FIGURE, TABLE, run_sweep

        with reported_errors(interrupted):
            def progress(name: str):
                return RunProgress(f"powderbed repose --sweep {name}", plain_interval_s=60.0)

            rows = run_sweep(cfg, run_dir, force=force, progress=progress, echo=click.echo)
        click.echo(f"Finished {len(rows)} points. Results in {run_dir}: {TABLE} (angle vs parameters), "
                   f"{FIGURE}, points/<name>/ (one run each)")
        return

    with reported_errors(interrupted):
        with RunProgress(f"powderbed repose -> {run_dir}") as progress:
            summary = run_repose(cfg, run_dir, resume=resume_dir is not None, force=force, progress=progress)

    rest = "at rest" if summary["at_rest"] else "NOT at rest at phases.max_time_s"
    click.echo(f"Heap: {describe_angle(summary)} "
               f"(left {summary['angle_left_deg']:.1f}, right {summary['angle_right_deg']:.1f}; heap "
               f"{summary['heap_height_mm']:.3f} mm high, {rest} at t = {summary['end_time_s']:.3f} s; "
               f"{summary['n_particles']} particles, {summary['removed_count']} removed; "
               f"{summary['wall_time_s']:.0f} s wall).")
    click.echo(f"Results in {run_dir}: summary.json, profile.png, profile.csv, final.h5, "
               + ("final.vtu, " if "final_vtk" in summary["files"] else "") + "log.csv, config.toml")
