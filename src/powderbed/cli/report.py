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
def report(study_dir: Path, export_dir: Path | None) -> None:
    """Regenerate layers.csv, strips.csv, figures/ and report.html of STUDY_DIR without re-running anything."""
    from powderbed.errors import reported_errors

    with reported_errors():
        if export_dir is not None:
            from powderbed.study.export import export_results
            path = export_results(study_dir, export_dir)
        else:
            from powderbed.study.report import build_report
            path = build_report(study_dir)
    click.echo(f"report: {path}")
