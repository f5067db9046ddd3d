"""`powderbed study`: run a cohesion sweep end to end and write its report."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("study")
@click.argument("study_file", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", "study_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="study directory: layers/, layers.csv, strips.csv, figures/, report.html")
@click.option("--quick", is_flag=True,
              help="run the packaged quick study (quick preset, gamma = 0, 0.25, 0.5 mJ/m2, one seed)")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="layers run at once (default: the study's [execution] value, else as many as fit the cores)")
@click.option("--threads", type=click.IntRange(min=1), default=None,
              help="numba threads per layer, native engine (default: cores // workers)")
@click.option("--engine", type=click.Choice(["native", "lammps"]), default=None,
              help="simulation engine of every layer (default: the study's [execution] engine, else native)")
@click.option("--ranks", type=click.IntRange(min=1), default=None,
              help="MPI ranks per layer, lammps engine (default: cores // workers)")
@click.option("--force", is_flag=True,
              help="recompute layers whose stored results were made with a different configuration")
@click.option("--status-every", "status_every_s", type=click.FloatRange(min=1.0), default=600.0, show_default=True,
              help="seconds between one-line progress reports when the output is not a terminal (a log file)")
def study(study_file: Path | None, study_dir: Path, quick: bool, workers: int | None, threads: int | None,
          engine: str | None, ranks: int | None, force: bool, status_every_s: float) -> None:
    """Simulate and analyse every layer of STUDY_FILE (a study TOML, see docs/study.md), then write
    layers.csv, strips.csv, the SPEC 5 figures and report.html into the output directory.

    Finished layers are skipped and interrupted ones resume from their checkpoint when the
    same command is run again. On a terminal the progress is a live table; with the output
    in a file (nohup, a batch job) a line every --status-every seconds says where each running
    layer is and when the study should end.
    """
    from rich.console import Console

    from powderbed.errors import reported_errors
    from powderbed.study.config import load_study
    from powderbed.study.report import build_report
    from powderbed.study.runner import StudyInterrupted, run_study

    if quick == (study_file is not None):
        raise click.UsageError("give either a STUDY_FILE or --quick (the packaged quick study), not both or neither")
    console = Console()
    with reported_errors():
        plan = load_study(None if quick else study_file)
        if engine is not None:
            plan = plan.with_engine(engine)
        try:
            outcome = run_study(plan, study_dir, workers=workers, threads=threads, ranks=ranks, force=force,
                                console=console, status_every_s=status_every_s)
        except StudyInterrupted as exc:
            console.print(f"[yellow]{exc}[/]")
            raise SystemExit(exc.exit_code) from None
        report = build_report(study_dir)
    ran, skipped = outcome["ran"], outcome["skipped"]
    console.print(f"{len(ran)} layer(s) run, {len(skipped)} already done, in {outcome['wall_s']:.1f} s")
    click.echo(f"report: {report}")
