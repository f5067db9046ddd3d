"""The study report: one self-contained HTML page (figures embedded, tables, parameters, version).

The page needs no server and no other file: every figure is a base64 PNG inside
it (the SVG and PNG files next to it are linked for download). A small script
marks any figure that failed to load and records, on ``<body>``, how many
images loaded (``data-images-loaded``), how many did not
(``data-images-broken``) and the page height in pixels (``data-page-height``).
"""

from __future__ import annotations

import base64
import html
import math
import re
import time
from pathlib import Path

from powderbed import __version__, atomic
from powderbed.study.fidelity import fidelity_html
from powderbed.study.figures import FigureFile
from powderbed.study.tables import (COMMIT_DIGITS, StudyResults, layer_rows, scatter_rows, strip_rows, swept_text,
                                    trend_rows, value_label)

REPORT_NAME = "report.html"

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 1200px;
       padding: 0 1em; color: #222; line-height: 1.4; }
h1 { margin-bottom: 0.2em; } .meta { color: #666; margin-top: 0; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; white-space: nowrap; }
th { background: #f0f0f0; position: sticky; top: 0; } td:first-child, th:first-child { text-align: left; }
.scroll { overflow-x: auto; max-height: 40em; }
figure { margin: 1.5em 0; page-break-inside: avoid; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; } pre { background: #f7f7f7; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
.broken { color: #b00; font-weight: bold; }
"""

_CHECK_SCRIPT = """
window.addEventListener("load", function () {
  var images = document.images, loaded = 0, broken = 0;
  for (var i = 0; i < images.length; i++) {
    var img = images[i];
    if (img.complete && img.naturalWidth > 0) { loaded++; continue; }
    broken++;
    var note = document.createElement("p");
    note.className = "broken";
    note.textContent = "figure " + img.getAttribute("data-figure") + " failed to load";
    img.parentNode.insertBefore(note, img);
  }
  document.body.setAttribute("data-images-loaded", loaded);
  document.body.setAttribute("data-images-broken", broken);
  document.body.setAttribute("data-page-height", document.documentElement.scrollHeight);
});
"""


def _format_cell(value) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return f"{value:.4g}"
    return html.escape(str(value))


def _html_table(rows: list[dict], table_id: str) -> str:
    if not rows:
        return "<p>(no rows)</p>"
    columns = list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "\n".join("<tr>" + "".join(f"<td>{_format_cell(row.get(c, ''))}</td>" for c in columns) + "</tr>"
                     for row in rows)
    return f'<div class="scroll"><table id="{table_id}"><thead><tr>{head}</tr></thead><tbody>\n{body}\n</tbody></table></div>'


def scatter_table(results: StudyResults) -> list[dict]:
    """One row per window statistic, one column per Bo with at least 2 seeds: "mean ± seed sd [strip sd]"."""
    rows = [row for row in scatter_rows(results) if row["n_seeds"] >= 2]
    labels: dict[tuple, str] = {}  # (Bo, swept values) -> column heading, in the rows' order
    for row in rows:
        point = (row["bond_number"], *(row.get(key) for key in results.swept_keys))
        if point not in labels:
            swept = ", ".join(f"{key} = {value_label(v)}" for key, v in zip(results.swept_keys, point[1:]))
            labels[point] = f"Bo = {point[0]:.4g} (γ = {row['gamma_mJ_m2']:.4g})" + (f", {swept}" if swept else "")
    cell = {(row["bond_number"], *(row.get(key) for key in results.swept_keys), row["statistic"]): row
            for row in rows}
    table = []
    for key in dict.fromkeys(row["statistic"] for row in rows):
        entry = {"statistic": key}
        for point, label in labels.items():
            row = cell.get((*point, key))
            entry[label] = ("-" if row is None or not math.isfinite(row["mean"]) else
                            f"{row['mean']:.4g} ± {row['seed_sd']:.2g} [{row['strip_sd']:.2g}]")
        table.append(entry)
    return table


def _scatter_html(results: StudyResults) -> str:
    """The seed and strip scatter of the window statistics at every Bo with at least 2 seeds."""
    table = scatter_table(results)
    explanation = ("at each Bo with several seeds, the mean over the seeds ± the standard deviation between "
                   "them, and in brackets the standard deviation between the strips of one layer (mean over "
                   "the seeds). With 2 seeds the seed sd is itself uncertain by about 70 %, and a pair that happens to "
                   "agree closely can understate it several times (docs/validation.md). Every Bo and "
                   "statistic is in <a href=\"scatter.csv\">scatter.csv</a>.</p>")
    if not table:
        return ("<p>No Bo of this study has 2 seeds (add seeds, e.g. sweep.more_seeds, for the seed scatter). "
                "How far a window value can be trusted: " + explanation)
    return "<p>How far a window value can be trusted: " + explanation + _html_table(table, "scatter-table")


def trends_table(results: StudyResults) -> list[dict]:
    """One row per window statistic (and series): Bo and value at both ends, change over the pooled seed sd,
    slope per 100 Bo ± se, Spearman rho (p); empty with fewer than 3 layers."""
    rows = trend_rows(results)
    if not rows or all(row["n_layers"] < 3 for row in rows):
        return []

    def number(value, digits=3) -> str:
        return "-" if not math.isfinite(value) else f"{value:.{digits}g}"

    table = []
    for row in rows:
        entry = {key: value_label(row[key]) for key in results.swept_keys}
        entry.update({
            "statistic": row["statistic"], "layers": row["n_layers"],
            "Bo": f"{number(row['bo_min'])} → {number(row['bo_max'])}",
            "value": f"{number(row['first'], 4)} → {number(row['last'], 4)}",
            "change / pooled seed sd": number(row["change_in_seed_sd"], 2),
            "slope per 100 Bo ± se": f"{number(row['slope_per_100_bo'])} ± {number(row['slope_se'], 2)}",
            "Spearman ρ (p)": f"{number(row['spearman_rho'], 2)} ({number(row['spearman_p'], 2)})",
        })
        table.append(entry)
    return table


def _trends_html(results: StudyResults) -> str:
    """Each window statistic's change with Bo (trends.csv), one row per statistic and series."""
    table = trends_table(results)
    if not table:
        return "<p>Fewer than 3 layers: no trend with Bo to fit.</p>"
    intro = ("<p>How each window statistic changes with Bo, from every layer's value (all seeds): the mean "
             "at the lowest and the highest Bo, their difference in units of the pooled seed-to-seed sd "
             "(where some Bo has 2 seeds), a least-squares slope with its standard error, and the rank "
             "correlation with Bo with its p-value (a monotonic trend, linear or not). A |change| of a few "
             "seed sd, or p &lt; 0.05, is a trend the seeds resolve; also in <a href=\"trends.csv\">trends.csv</a>.</p>")
    return intro + _html_table(table, "trends-table")


#: columns of the layer summary table in the report (all of them are in layers.csv)
KEY_COLUMNS = ("layer", "gamma_mJ_m2", "bond_number", "seed", "n_particles_layer", "phi_mean", "phi_gap",
               "window_fill", "Sa", "Sq", "Ssk", "Sku", "Qk_std", "Qk_skew", "Qpk_std", "Qpk_skew", "E_Lambda",
               "lambda_ml", "powder_layer_count", "powder_removed_x_min_count", "powder_removed_x_max_count",
               "wall_s")


def _key_columns(rows: list[dict], swept_keys: list[str]) -> list[dict]:
    """KEY_COLUMNS of each row, with the swept keys' columns after the seed."""
    at = KEY_COLUMNS.index("seed") + 1
    columns = (*KEY_COLUMNS[:at], *swept_keys, *KEY_COLUMNS[at:])
    return [{key: row[key] for key in columns if key in row} for row in rows]


def _swept_summary(results: StudyResults) -> str:
    """A summary item naming the swept scenario keys, their values and tags (nothing without)."""
    if not results.swept_keys:
        return ""
    tags = results.sweep_tags()
    items = "; ".join(
        f"<code>{html.escape(key)}</code> = {html.escape(', '.join(value_label(v) for v in values))}"
        + (f" (tag <code>{html.escape(tags[key])}</code> in layer names)" if tags.get(key) else "")
        for key, values in results.swept_keys.items())
    n_series = len(results.series())
    return (f"<li>Swept scenario keys (sweep.keys; every γ × every combination × every seed, {n_series} "
            f"series): {items}. Figures against Bo draw one line per series.</li>")


def _window_warnings(results: StudyResults) -> str:
    """A list of the layers whose analysis window is partly bare substrate (window_fill below the warning)."""
    from powderbed.analysis.profile import WINDOW_FILL_WARNING

    items, unknown = [], []
    for layer in results.layers:
        fill = layer.metric("window_fill")
        if math.isnan(fill):
            unknown.append(layer.name)
            continue
        if not fill < WINDOW_FILL_WARNING:
            continue
        bare = [f"{s['x0_mm']:g}-{s['x1_mm']:g}" for s in layer.strips
                if isinstance(s.get("window_fill"), (int, float)) and s["window_fill"] < WINDOW_FILL_WARNING]
        swept = f", {html.escape(swept_text(layer.swept))}" if layer.swept else ""
        items.append(f"<li>{html.escape(layer.name)} (γ = {layer.gamma_mJ_m2:.4g} mJ/m²{swept}, seed {layer.seed}): "
                     "the layer "
                     f"fills {fill:.0%} of the window" + (f"; strips partly bare: x = {', '.join(bare)} mm" if bare else "")
                     + "</li>")
    note = (f"<p>Not computed (analysed before window_fill existed; <code>--force</code> re-analyses): "
            f"{html.escape(', '.join(unknown))}.</p>" if unknown else "")
    if not items:
        return (f"<p>Every analysed layer fills its analysis window (window_fill ≥ {WINDOW_FILL_WARNING:g}: bins "
                "of the window with a layer, docs/analysis.md).</p>" + note)
    return (f'<p class="broken">Partly empty windows: their statistics mix layer and bare substrate '
            f"(window_fill &lt; {WINDOW_FILL_WARNING:g}).</p><ul>{''.join(items)}</ul>" + note)


def _figure_html(figure: FigureFile, study_dir: Path) -> str:
    data = base64.b64encode(figure.png.read_bytes()).decode("ascii")
    png, svg = (html.escape(str(p.relative_to(study_dir))) for p in (figure.png, figure.svg))
    caption = html.escape(figure.caption)
    return (f'<figure id="fig-{figure.name}">\n'
            f'<img data-figure="{figure.name}" alt="{caption}" src="data:image/png;base64,{data}">\n'
            f'<figcaption><b>{html.escape(figure.title)}.</b> {caption} '
            f'(files: <a href="{svg}">{svg}</a>, <a href="{png}">{png}</a>)</figcaption>\n</figure>')


def _engine_text(record: dict) -> str:
    """The simulation engine of the study's layers, from study.json (studies before engines: native)."""
    if record.get("engine", "native") == "lammps":
        return (f"LAMMPS (pair_style granular, docs/lammps.md), {record.get('ranks_per_layer')} MPI rank(s) "
                "per layer")
    return "powderbed native DEM engine (SPEC.md 2)"


def layer_code_note(results: StudyResults) -> str:
    """Whether the layers' commits (at start and at a resume's finish) share the code that computes a layer:
    plain text, paths in `backticks` (empty with fewer than 2 commits)."""
    from powderbed.provenance import LAMMPS_CODE, LAYER_CODE, layer_code_changes

    commits = []
    for layer in results.layers:
        for origin in (layer.provenance, layer.summary.get("provenance_at_finish") or {}):
            if origin.get("commit") and origin["commit"] not in commits:
                commits.append(origin["commit"])
    if len(commits) < 2:
        return ""
    engine = results.study.get("engine", "native")
    paths = LAYER_CODE + (LAMMPS_CODE if engine == "lammps" else ())
    scope = ", ".join(f"`{path}`" for path in paths if not path.startswith(":"))
    changes = {other: layer_code_changes(commits[0], other, engine) for other in commits[1:]}
    unknown = [c[:COMMIT_DIGITS] for c, files in changes.items() if files is None]
    differing = {c[:COMMIT_DIGITS]: files for c, files in changes.items() if files}
    text = (f"{len(commits)} commits made these layers, counting those that finished a resumed layer: "
            f"{', '.join(c[:COMMIT_DIGITS] for c in commits)}. ")
    if not unknown and not differing:
        return text + (f"The code that computes a layer (powderbed's {scope}; the repose scenario aside) is the same in "
                       "all of them (`git diff` in this checkout): they differ in the study, report, I/O, "
                       "CLI or documentation only.")
    if differing:
        text += f"The code that computes a layer differs from {commits[0][:COMMIT_DIGITS]} in: " + "; ".join(
            f"{c} ({', '.join(files)})" for c, files in differing.items()) + ". "
    if unknown:
        text += f"This checkout cannot compare {', '.join(unknown)} (no git, or commits it does not hold). "
    return text.rstrip()


def _code_spans(text: str) -> str:
    """Plain text with `backtick` spans as HTML with <code> elements."""
    return re.sub(r"`([^`]*)`", r"<code>\1</code>", html.escape(text, quote=False))


def software_table(results: StudyResults) -> tuple[list[dict], list[str], list[str]]:
    """(rows: one per commit, dirty flag, versions and CPU with the layers it made; layers resumed with
    other software; layers without a record) from summary.json ``provenance``."""
    groups: dict[tuple, list[str]] = {}
    unknown, changed = [], []
    for layer in results.layers:
        origin = layer.provenance
        if not origin:
            unknown.append(layer.name)
            continue
        libraries = origin.get("libraries") or {}
        key = (origin.get("commit") or "not a git checkout", origin.get("dirty"), origin.get("powderbed_version"),
               ", ".join(f"{name} {libraries[name]}" for name in sorted(libraries) if libraries[name]),
               f"{origin.get('cpu', '?')} ({origin.get('cpu_count', '?')} cores"
               + (f", target {origin['cpu_target']})" if origin.get("cpu_target") else ")"), origin.get("python"))
        groups.setdefault(key, []).append(layer.name)
        if layer.software_changed:
            changed.append(layer.name)
    rows = [{"commit": commit[:COMMIT_DIGITS], "uncommitted changes": {None: "?", True: "yes", False: "no"}[dirty],
             "powderbed": version, "Python": python, "libraries": libraries, "CPU": cpu,
             "layers": ", ".join(names)}
            for (commit, dirty, version, libraries, cpu, python), names in groups.items()]
    return rows, changed, unknown


#: what the software table is, for the report and the Markdown summary
SOFTWARE_TEXT = ("The software and machine each layer's simulation started with (summary.json `provenance`; the "
                 "commit of the source checkout and whether it had uncommitted changes).")


def _software_html(results: StudyResults) -> str:
    """Which source commit, library versions and CPU made which layers (summary.json ``provenance``)."""
    rows, changed, unknown = software_table(results)
    text = f"<p>{_code_spans(SOFTWARE_TEXT)}</p>"
    if rows:
        text += _html_table(rows, "software-table")
    if changed:
        text += ("<p>Resumed with other software than they started with (summary.json "
                 f"<code>provenance_at_finish</code>): {html.escape(', '.join(changed))}.</p>")
    note = layer_code_note(results)
    if note:
        text += f"<p>{_code_spans(note)}</p>"
    if unknown:
        text += f"<p>Not recorded (made before powderbed recorded it): {html.escape(', '.join(unknown))}.</p>"
    return text


def _unfinished_html(results: StudyResults) -> str:
    """A warning naming the layers a partial report leaves out (nothing for a complete study)."""
    if not results.unfinished:
        return ""
    total = len(results.layers) + len(results.unfinished)
    return (f'<p class="broken">Partial report: {len(results.layers)} of {total} layers have finished. Not yet in '
            f"the tables, figures and trends: {html.escape(', '.join(results.unfinished))}. "
            "Run <code>powderbed report</code> again when the study has ended.</p>")


def write_report(results: StudyResults, figures: list[FigureFile], study_dir: str | Path) -> Path:
    """Write STUDY_DIR/report.html and return its path."""
    study_dir = Path(study_dir)
    record = results.study
    gammas, seeds, bonds, wall = results.gammas(), results.seeds(), list(results.bond_numbers()), results.wall_s
    summary = (
        f"<ul><li>{len(results.layers)} layers: gamma = {', '.join(f'{g:.4g}' for g in gammas)} mJ/m²; "
        f"Bo = {', '.join(f'{b:.4g}' for b in bonds)} with d_ref = {results.reference_diameter_um:.4g} µm "
        f"(Bo = 36 γ / (ρ_p d_ref² g), ρ_p = {record['density_kg_m3']:.6g} kg/m³); seeds {', '.join(map(str, seeds))}.</li>"
        f"{_swept_summary(results)}"
        f"<li>Total layer wall time (simulation + analysis, summed over layers): {wall:.1f} s.</li>"
        f"<li>Results made with powderbed {html.escape(str(record.get('powderbed_version')))}; "
        f"report written by powderbed {html.escape(__version__)} on {time.strftime('%Y-%m-%d %H:%M:%S %Z')}.</li></ul>")
    rows = layer_rows(results)
    swept_note = ", swept keys" if results.swept_keys else ""
    figure_index = "".join(f'<li><a href="#fig-{f.name}">{html.escape(f.title)}</a></li>' for f in figures)
    options = "\n".join(f"{key} = {value!r}" for key, value in sorted(record["analysis_options"].items()))
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="powderbed {html.escape(__version__)}">
<title>{html.escape(record['title'])}</title>
<style>{_CSS}</style>
</head>
<body>
<h1>{html.escape(record['title'])}</h1>
<p class="meta">powderbed {html.escape(__version__)} · {html.escape(str(study_dir.resolve()))}</p>
<h2>Summary</h2>
{_unfinished_html(results)}
{summary}
{fidelity_html(record['base_scenario_toml'])}
<h2>Layers</h2>
<p>One row per layer: the main global metrics over the analysis window (SPEC.md 4). Every metric is in
the full table below and in <a href="layers.csv">layers.csv</a>.</p>
{_html_table(_key_columns(rows, list(results.swept_keys)), "layers-summary")}
<p>φ is given with the packing box up to each region's mean free-surface height (phi_mean, the SPEC 4.1
default) and up to the tool gap (phi_gap) side by side; window_fill is the share of the analysis window
that holds a layer; the powder_* columns are the final mass balance (particles in the layer behind the
blade, removed behind x = 0, removed past x = L; every category in layers.csv).</p>
<h3>Window filling</h3>
{_window_warnings(results)}
<h3>Scatter between seeds and between strips</h3>
{_scatter_html(results)}
<h3>Trends with Bo</h3>
{_trends_html(results)}
<details><summary>All metrics of every layer</summary>
{_html_table(rows, "layers-table")}
</details>
<h2>Figures</h2>
<ol>{figure_index}</ol>
{chr(10).join(_figure_html(f, study_dir) for f in figures)}
<h2>Strips</h2>
<details><summary>Per-strip metrics of every layer (also in <a href="strips.csv">strips.csv</a>)</summary>
{_html_table(strip_rows(results), "strips-table")}
</details>
<h2>Parameters</h2>
<h3>Study file</h3>
<pre>{html.escape(record['study_toml'], quote=False)}</pre>
<h3>Engine</h3>
<p>{_engine_text(record)}</p>
<h3>Software and machine</h3>
{_software_html(results)}
<h3>Analysis options</h3>
<pre>{html.escape(options, quote=False)}</pre>
<details><summary>Base scenario (every layer: this, with its own surface energy{swept_note} and seed)</summary>
<pre>{html.escape(record['base_scenario_toml'], quote=False)}</pre>
</details>
<script>{_CHECK_SCRIPT}</script>
</body>
</html>
"""
    path = study_dir / REPORT_NAME
    atomic.write_text(path, page)
    return path


def build_report(study_dir: str | Path, partial: bool = False) -> Path:
    """Tables, figures, summary.md and report.html of STUDY_DIR from its stored layer results; returns the
    report path.

    ``partial``: from the layers finished so far (a study still running), the report saying which are not.
    """
    from powderbed.study.figures import render_figures
    from powderbed.study.tables import load_results, write_tables

    study_dir = Path(study_dir)
    results = load_results(study_dir, partial=partial)
    write_tables(results, study_dir)
    figures = render_figures(results, study_dir / "figures")
    from powderbed.study.markdown import write_summary  # it builds on this module's tables

    write_summary(results, figures, study_dir)
    return write_report(results, figures, study_dir)
