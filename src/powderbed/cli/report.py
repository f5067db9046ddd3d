"""`powderbed report`: re-render a study's tables, figures and report.html from stored results."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("report")
@click.argument("study_dir", type=click.Path(file_okay=False, path_type=Path))
def report(study_dir: Path) -> None:
    """Regenerate layers.csv, strips.csv, figures/ and report.html of STUDY_DIR without re-running anything."""
    from powderbed.errors import reported_errors
    from powderbed.study.report import build_report

    with reported_errors():
        path = build_report(study_dir)
    click.echo(f"report: {path}")
