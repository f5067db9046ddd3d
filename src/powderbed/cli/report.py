"""`powderbed report`: re-render a study's tables, figures and report.html from stored results."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("report")
@click.argument("study_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--export", "export_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Copy the results without the particle files (records, logs, analysis tables, height maps "
                   "reduced for the figure) into this folder and render the report there, e.g. to commit a "
                   "worked example; `powderbed report` on that folder re-renders it.")
@click.option("--partial", is_flag=True,
              help="Report the layers finished so far of a study still running (the report names the others); "
                   "the study's own report at its end replaces it.")
def report(study_dir: Path, export_dir: Path | None, partial: bool) -> None:
    """Regenerate layers.csv, strips.csv, figures/ and report.html of STUDY_DIR without re-running anything."""
    from powderbed.errors import reported_errors

    if partial and export_dir is not None:
        raise click.UsageError("--export copies a finished study; leave out --partial, or wait for the study to end")
    with reported_errors():
        if export_dir is not None:
            from powderbed.study.export import export_results
            path = export_results(study_dir, export_dir)
        else:
            from powderbed.study.report import build_report
            path = build_report(study_dir, partial=partial)
    click.echo(f"report: {path}")
