"""A study's key tables as one Markdown page, ``summary.md``: readable where report.html is not rendered
(a repository's web view, a terminal), and the numbers a worked example's text quotes.

It holds the summary (layers, gamma, Bo, seeds, wall time), the main columns of layers.csv, the
seed and strip scatter, the trends with Bo and the software and machine table, from the same
builders as the HTML report (``powderbed.study.report``); figures are linked, not embedded.
"""

from __future__ import annotations

import math
from pathlib import Path

from powderbed import atomic
from powderbed.study.figures import FigureFile
from powderbed.study.report import (SOFTWARE_TEXT, layer_code_note, scatter_table, software_table,
                                    trends_table)
from powderbed.study.tables import StudyResults, layer_rows

SUMMARY_NAME = "summary.md"
#: layers.csv columns of the Markdown layer table (the HTML report has more; layers.csv all)
MARKDOWN_COLUMNS = ("layer", "bond_number", "seed", "n_particles_layer", "phi_mean", "phi_gap", "window_fill",
                    "Sa", "Sq", "Ssk", "Sku", "Qk_std", "Qk_skew", "E_Lambda", "Lambda_mean", "simulation_wall_s")


def _cell(value) -> str:
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return "-" if math.isnan(value) else f"{value:.4g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: list[dict]) -> str:
    """A GitHub-flavoured Markdown table of ``rows`` (the first row's keys are the columns)."""
    if not rows:
        return "(no rows)\n"
    columns = list(rows[0])
    lines = ["| " + " | ".join(_cell(c) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(row.get(c, "")) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _layer_table(results: StudyResults) -> list[dict]:
    """MARKDOWN_COLUMNS of every layer (the swept keys after the seed), the simulation wall time in hours."""
    columns = (*MARKDOWN_COLUMNS[:3], *results.swept_keys, *MARKDOWN_COLUMNS[3:])
    table = []
    for row in layer_rows(results):
        entry = {key: row[key] for key in columns if key in row}
        entry["simulation wall (h)"] = entry.pop("simulation_wall_s") / 3600.0
        table.append(entry)
    return table


def write_summary(results: StudyResults, figures: list[FigureFile], study_dir: str | Path) -> Path:
    """Write STUDY_DIR/summary.md and return its path."""
    study_dir = Path(study_dir)
    record = results.study
    gammas, bonds, seeds = results.gammas(), list(results.bond_numbers()), results.seeds()
    hours = results.wall_s / 3600.0
    parts = [f"# {record['title']}\n"]
    if results.unfinished:
        parts.append(f"> **Partial:** {len(results.layers)} of {len(results.layers) + len(results.unfinished)} "
                     f"layers have finished; not yet here: {', '.join(results.unfinished)}.\n")
    parts.append(
        f"- {len(results.layers)} layer{'s' if len(results.layers) != 1 else ''}: gamma = {', '.join(f'{g:.4g}' for g in gammas)} mJ/m^2, "
        f"Bo = {', '.join(f'{b:.4g}' for b in bonds)} (d_ref = {results.reference_diameter_um:.4g} um); "
        f"seeds {', '.join(map(str, seeds))}.\n"
        f"- Layer wall time, simulation + analysis, summed over the layers: {hours:.2f} h.\n"
        "- Everything below is in [report.html](report.html) with the figures; every column in "
        "[layers.csv](layers.csv), [strips.csv](strips.csv), [scatter.csv](scatter.csv) and "
        "[trends.csv](trends.csv).\n")
    parts.append("## Layers\n\nWindow statistics (SPEC.md 4) of each layer and the wall time of its simulation.\n\n"
                 + markdown_table(_layer_table(results)))
    scatter = scatter_table(results)
    parts.append("## Scatter between seeds and between strips\n\n"
                 + ("At each Bo with 2 seeds or more: mean over the seeds ± the sd between them [the sd between the "
                    "strips of one layer]. With 2 seeds the sd is itself uncertain by about 70 %.\n\n"
                    + markdown_table(scatter) if scatter else
                    "No Bo of this study has 2 seeds.\n"))
    trends = trends_table(results)
    parts.append("## Trends with Bo\n\n"
                 + ("Mean at the lowest -> highest Bo, that change over the pooled seed sd, the least-squares slope "
                    "± its standard error, Spearman's rank correlation with Bo (p).\n\n" + markdown_table(trends)
                    if trends else "Fewer than 3 layers: no trend with Bo to fit.\n"))
    software, changed, unknown = software_table(results)
    text = [SOFTWARE_TEXT + "\n"]
    if software:
        text.append(markdown_table(software))
    if changed:
        text.append(f"Resumed with other software than they started with: {', '.join(changed)}.\n")
    note = layer_code_note(results)
    if note:
        text.append(note + "\n")
    if unknown:
        text.append(f"Not recorded (made before powderbed recorded it): {', '.join(unknown)}.\n")
    parts.append("## Software and machine\n\n" + "\n".join(text))
    if figures:
        parts.append("## Figures\n\n" + "".join(
            f"- [{figure.title}]({figure.png.relative_to(study_dir).as_posix()})\n" for figure in figures))
    path = study_dir / SUMMARY_NAME
    atomic.write_text(path, "\n".join(parts))
    return path
