"""Aggregate a finished study: read every layer's stored analysis, write layers.csv and strips.csv.

Everything here reads files only (STUDY_DIR/study.json and each layer's
layer.json and analysis/ directory), so ``powderbed report`` can re-render a study
without running anything.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from powderbed.atomic import write_text
from powderbed.scenarios.mass_balance import CATEGORIES
from powderbed.scenarios.rundir import SUMMARY
from powderbed.study.layout import ANALYSIS_DIR, LAYERS_DIR, STUDY_RECORD, read_record

LAYERS_TABLE = "layers.csv"
STRIPS_TABLE = "strips.csv"
SCATTER_TABLE = "scatter.csv"
TRENDS_TABLE = "trends.csv"
#: hex digits of a commit in the tables (git's short form is 7; 12 stays unique in any project this size)
COMMIT_DIGITS = 12
#: window statistics whose scatter between seeds and between strips scatter.csv gives
SCATTER_STATISTICS = ("phi_mean", "phi_gap", "exposed_fraction", "window_fill", "Sa", "Sq", "Ssk", "Sku",
                      "Qk_std", "Qk_skew", "Qpk_std", "Qpk_skew", "E_Lambda", "Lambda_mean", "lambda_ml")


class ResultsError(RuntimeError):
    """STUDY_DIR lacks the results a report needs; the message says which and how to get them."""

    bad_input = True


@dataclass
class LayerResult:
    """The stored results of one layer.

    Attributes:
        name, gamma_mJ_m2, bond_number, seed: the layer (gamma in mJ/m^2, Bo dimensionless).
        record: its layer.json (hashes, particle count, wall times).
        global_metrics: SPEC 4 metrics of the whole analysis window.
        strips: one dict per strip, with x0_mm and x1_mm.
        directory: the layer's analysis directory.
        swept: the layer's value of each swept scenario key (``sweep.keys``; empty without).
    """

    name: str
    gamma_mJ_m2: float
    bond_number: float
    seed: int
    record: dict
    global_metrics: dict[str, float]
    strips: list[dict[str, float]]
    directory: Path
    swept: dict = field(default_factory=dict)

    @property
    def series(self) -> tuple:
        """The layer's values of the swept keys, in the study's key order: layers of one series differ
        only in gamma and seed."""
        return tuple(json.dumps(value) for value in self.swept.values())

    @cached_property
    def distributions(self) -> dict[str, np.ndarray]:
        """Per-triangle, per-cell and per-grid-point arrays of the layer (distributions.npz)."""
        with np.load(self.directory / "distributions.npz") as data:
            return {key: data[key] for key in data.files}

    def height_map(self) -> tuple[np.ndarray, float, float, float, float]:
        """(z_s (nx, ny) (m), x0, y0, dx, dy (m)) of the stored height map (height_map.npz)."""
        with np.load(self.directory / "height_map.npz") as data:
            return (data["z_m"], float(data["x0_m"]), float(data["y0_m"]), float(data["dx_m"]),
                    float(data["dy_m"]))

    def extent_mm(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the height-map grid, i.e. the analysis window over the periodic width (mm)."""
        z, x0, y0, dx, dy = self.height_map()
        return x0 * 1e3, (x0 + dx * z.shape[0]) * 1e3, y0 * 1e3, (y0 + dy * z.shape[1]) * 1e3

    def metric(self, key: str) -> float:
        """A global metric, NaN when the analysis did not produce it."""
        value = self.global_metrics.get(key)
        return float(value) if isinstance(value, (int, float)) else math.nan

    @cached_property
    def summary(self) -> dict:
        """The run's summary.json (empty for a layer without one)."""
        path = self.directory.parent / SUMMARY
        return json.loads(path.read_text()) if path.is_file() else {}

    @property
    def mass_balance(self) -> dict:
        """The run's final mass balance (summary.json ``mass_balance``: category -> {count, volume_mm3});
        empty for a run that did not record one."""
        return self.summary.get("mass_balance") or {}

    @property
    def provenance(self) -> dict:
        """Software and machine the run started with (summary.json ``provenance``; empty for a run made
        before powderbed recorded it)."""
        return self.summary.get("provenance") or {}

    @property
    def software_changed(self) -> bool:
        """True when a resumed run finished with another commit or version than it started with."""
        return bool(self.summary.get("provenance_at_finish"))

    @property
    def wall_s(self) -> float:
        """Simulation plus analysis wall time (s)."""
        return float(self.record.get("simulation_wall_s") or 0.0) + float(self.record.get("analysis_wall_s") or 0.0)


@dataclass
class StudyResults:
    """All stored results of a study, layers sorted by Bo then seed.

    Attributes:
        study_dir: the study directory.
        study: study.json (title, texts, options, d_ref, layer list).
        layers: the finished layers.
        unfinished: layers of the study without a finished analysis (only in a partial load).
    """

    study_dir: Path
    study: dict
    layers: list[LayerResult] = field(default_factory=list)
    unfinished: list[str] = field(default_factory=list)

    @property
    def reference_diameter_um(self) -> float:
        return float(self.study["reference_diameter_um"])

    def gammas(self) -> list[float]:
        """Distinct surface energies of the study (mJ/m^2), ascending."""
        return sorted({layer.gamma_mJ_m2 for layer in self.layers})

    def seeds(self) -> list[int]:
        """Distinct seeds of the study, ascending."""
        return sorted({layer.seed for layer in self.layers})

    @property
    def wall_s(self) -> float:
        """Simulation plus analysis wall time summed over the layers (s)."""
        return sum(layer.wall_s for layer in self.layers)

    @property
    def swept_keys(self) -> dict[str, list]:
        """The other scenario keys the study swept and their values, in the study file's order (empty without)."""
        return _swept_keys(self.study)

    def sweep_tags(self) -> dict[str, str]:
        """The layer-name tag of each swept key (``mur`` for material.rolling_friction)."""
        return {entry["key"]: entry.get("tag", "") for entry in self.study.get("swept_keys") or []}

    def bond_numbers(self) -> np.ndarray:
        """Distinct Bo of the study, ascending."""
        return np.array(sorted({layer.bond_number for layer in self.layers}))

    def series(self) -> list[tuple[tuple, str]]:
        """The series of the swept keys' values, in the study's order, each with its legend text
        ("material.rolling_friction = 0.1"); one series with an empty text when no key was swept."""
        found: dict[tuple, str] = {}
        for layer in self.layers:
            found.setdefault(layer.series, swept_text(layer.swept))
        order = _series_order(self.swept_keys)
        return sorted(found.items(), key=lambda item: order.get(item[0], len(order)))

    def first_seed_per_bond(self) -> list[LayerResult]:
        """One layer per Bo and series (its lowest seed), Bo ascending, then series: for figures that show
        one layer per value."""
        rank = {series: i for i, (series, _) in enumerate(self.series())}
        chosen: dict[tuple, LayerResult] = {}
        for layer in self.layers:
            chosen.setdefault((layer.bond_number, rank[layer.series]), layer)
        return [chosen[point] for point in sorted(chosen)]

    def layers_at(self, bond: float, series: tuple | None = None) -> list[LayerResult]:
        """The layers (every seed) at one Bo, of one series of the swept keys (None: of every series)."""
        return [layer for layer in self.layers
                if layer.bond_number == bond and (series is None or layer.series == series)]


def _swept_keys(study: dict) -> dict[str, list]:
    """study.json's swept keys (a list, to keep the study file's order) as key -> values."""
    return {entry["key"]: list(entry["values"]) for entry in study.get("swept_keys") or []}


def _series_order(swept_keys: dict[str, list]) -> dict[tuple, int]:
    """Index of each series (LayerResult.series) in the grid order of the study's swept keys."""
    return {tuple(json.dumps(v) for v in values): i for i, values in enumerate(itertools.product(*swept_keys.values()))}


def swept_text(swept: dict) -> str:
    """The values of swept keys as a legend names them: "material.rolling_friction = 0.1, ..."."""
    return ", ".join(f"{key} = {value_label(value)}" for key, value in swept.items())


def value_label(value) -> str:
    """A swept value in a legend or a table: 0.1, true, [0.1, 0.4]."""
    if isinstance(value, float):
        return f"{value:.6g}"
    return json.dumps(value) if not isinstance(value, str) else value


def load_results(study_dir: str | Path, partial: bool = False) -> StudyResults:
    """Read a study's stored results; every layer listed in study.json must be finished, or with
    ``partial`` at least one (the others are listed in ``unfinished``)."""
    study_dir = Path(study_dir)
    record_path = study_dir / STUDY_RECORD
    if not record_path.is_file():
        raise ResultsError(f"{study_dir} is not a study directory (no {STUDY_RECORD}): "
                           "run `powderbed study STUDY.toml -o DIR` first")
    study = json.loads(record_path.read_text())
    swept_keys = _swept_keys(study)
    layers, missing = [], []
    for entry in study["layers"]:
        directory = study_dir / LAYERS_DIR / entry["name"]
        record = read_record(directory)
        analysis = directory / ANALYSIS_DIR
        if record is None or record.get("status") != "done" or not (analysis / "metrics.json").is_file():
            missing.append(entry["name"])
            continue
        metrics = json.loads((analysis / "metrics.json").read_text())
        layers.append(LayerResult(
            name=entry["name"], gamma_mJ_m2=float(entry["gamma_mJ_m2"]), bond_number=float(entry["bond_number"]),
            seed=int(entry["seed"]), record=record, global_metrics=_scalars(metrics["global"]),
            strips=[_scalars(strip) for strip in metrics["strips"]], directory=analysis,
            swept={key: (entry.get("swept") or {}).get(key) for key in swept_keys},
        ))
    if partial and not layers:
        raise ResultsError(f"{study_dir}: no layer has finished its analysis yet, so there is nothing to report; "
                           "wait for the first layer of `powderbed study` to finish")
    if missing and not partial:
        raise ResultsError(f"{study_dir}: layer(s) {', '.join(missing)} have no finished analysis; "
                           "`powderbed report --partial` reports the finished ones; "
                           "run `powderbed study` on the same study file and directory to complete them")
    # Bo, then the swept keys' values in the order the study lists them, then seed
    order = _series_order(swept_keys)
    layers.sort(key=lambda layer: (layer.bond_number, order.get(layer.series, len(order)), layer.seed))
    return StudyResults(study_dir=study_dir, study=study, layers=layers, unfinished=missing)


def _scalars(metrics: dict) -> dict[str, float]:
    """The numeric entries of a metrics.json section; null (a non-finite value) becomes NaN."""
    return {key: math.nan if value is None else value for key, value in metrics.items()
            if value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))}


def _swept_columns(results: StudyResults, layer: LayerResult) -> dict:
    """One column per swept scenario key (its dotted name), the layer's value (lists as their JSON text)."""
    return {key: (value if isinstance(value, (int, float, str)) else json.dumps(value))
            for key, value in ((key, layer.swept.get(key)) for key in results.swept_keys)}


def layer_rows(results: StudyResults) -> list[dict]:
    """One row per layer: gamma, Bo, d_ref, seed, the swept keys, engine, particle counts, every global
    metric, wall times.

    n_particles_layer counts the whole final configuration, removed_count the particles that
    left the domain; the metric n_particles counts the centres inside the analysis window.
    powder_<category>_count and powder_<category>_volume_mm3 are the run's final mass balance
    (powderbed.scenarios.mass_balance; NaN where the run did not record it).
    worker_cpu_s is the CPU time of the layer's last worker process (it includes a resumed
    simulation's part only since the resume). threads, particle_steps_per_s, commit, dirty and cpu
    are the run's (summary.json; commit and dirty: the source checkout when the run started, empty
    outside a git checkout); software_changed_on_resume is True when a resumed run finished with
    other software than it started with (summary.json ``provenance_at_finish`` has it).
    """
    metric_keys: list[str] = []
    for layer in results.layers:
        metric_keys += [key for key in layer.global_metrics if key not in metric_keys]
    rows = []
    for layer in results.layers:
        row = {"layer": layer.name, "gamma_mJ_m2": layer.gamma_mJ_m2, "bond_number": layer.bond_number,
               "d_ref_um": results.reference_diameter_um, "seed": layer.seed,
               **_swept_columns(results, layer),
               "engine": layer.record.get("engine", "native"),
               "n_particles_layer": int(layer.record.get("n_particles", -1)),
               "removed_count": int(layer.record.get("removed_count", -1))}
        balance = layer.mass_balance
        for category in CATEGORIES:
            entry = balance.get(category, {})
            row[f"powder_{category}_count"] = entry.get("count", math.nan)
            row[f"powder_{category}_volume_mm3"] = entry.get("volume_mm3", math.nan)
        row.update({key: layer.metric(key) for key in metric_keys})
        row.update({"simulation_wall_s": float(layer.record.get("simulation_wall_s") or math.nan),
                    "analysis_wall_s": float(layer.record.get("analysis_wall_s") or math.nan),
                    "wall_s": layer.wall_s,
                    "worker_cpu_s": float(layer.record.get("worker_cpu_s") or math.nan)})
        row.update(_provenance_columns(layer))
        rows.append(row)
    return rows


def _provenance_columns(layer: LayerResult) -> dict:
    """The run's threads, throughput, source commit (with dirty flag and whether a resume changed it) and CPU."""
    origin = layer.provenance
    threads = layer.summary.get("threads")
    rate = layer.summary.get("particle_steps_per_s")
    return {"threads": int(threads) if isinstance(threads, (int, float)) else math.nan,
            "particle_steps_per_s": float(rate) if isinstance(rate, (int, float)) else math.nan,
            "commit": (origin.get("commit") or "")[:COMMIT_DIGITS],
            "dirty": "" if origin.get("dirty") is None else bool(origin["dirty"]),
            "software_changed_on_resume": layer.software_changed,
            "cpu": origin.get("cpu") or ""}


def strip_rows(results: StudyResults) -> list[dict]:
    """One row per strip of every layer, prefixed with the layer's gamma, Bo, seed and swept keys."""
    keys: list[str] = []
    for layer in results.layers:
        for strip in layer.strips:
            keys += [key for key in strip if key not in keys]
    rows = []
    for layer in results.layers:
        for strip in layer.strips:
            row = {"layer": layer.name, "gamma_mJ_m2": layer.gamma_mJ_m2, "bond_number": layer.bond_number,
                   "seed": layer.seed, **_swept_columns(results, layer)}
            row.update({key: strip.get(key, math.nan) for key in keys})
            rows.append(row)
    return rows


def _sd(values: list[float]) -> float:
    """Sample standard deviation of the finite values (NaN with fewer than 2)."""
    finite = [v for v in values if math.isfinite(v)]
    return float(np.std(finite, ddof=1)) if len(finite) >= 2 else math.nan


def scatter_rows(results: StudyResults) -> list[dict]:
    """One row per Bo, series of the swept keys and statistic of :data:`SCATTER_STATISTICS`: the mean
    over the seeds, the sample standard deviation between seeds (``seed_sd``, NaN with one seed) and
    between the strips of a layer (``strip_sd``, the mean over the seeds of each layer's strip sd).

    The seed sd is the uncertainty of one layer's window value; with n seeds it is itself uncertain
    by about 1/sqrt(2 (n - 1)) (71 % for 2 seeds)."""
    rows = []
    for bond in results.bond_numbers():
        for series, _ in results.series():
            layers = results.layers_at(float(bond), series)
            if not layers:
                continue
            first = layers[0]
            for key in SCATTER_STATISTICS:
                values = [layer.metric(key) for layer in layers]
                finite = [v for v in values if math.isfinite(v)]
                strip_sds = [_sd([float(strip.get(key, math.nan)) for strip in layer.strips]) for layer in layers]
                strip_sds = [v for v in strip_sds if math.isfinite(v)]
                rows.append({
                    "gamma_mJ_m2": first.gamma_mJ_m2, "bond_number": float(bond), **_swept_columns(results, first),
                    "statistic": key, "n_seeds": len(finite), "seeds": " ".join(str(layer.seed) for layer in layers),
                    "mean": float(np.mean(finite)) if finite else math.nan, "seed_sd": _sd(values),
                    "strip_sd": float(np.mean(strip_sds)) if strip_sds else math.nan,
                    "n_strips": len(first.strips)})
    return rows


#: up to this many points the rank correlation's p-value is exact (all n! pairings), beyond it asymptotic
EXACT_SPEARMAN_MAX = 8


def spearman(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Spearman's rank correlation of ``x`` and ``y`` and its two-sided p-value.

    With at most EXACT_SPEARMAN_MAX points the p-value is exact: the share of the n! pairings of
    the ranks whose |rho| reaches the observed one (ties keep their average ranks). scipy's t
    approximation, used beyond, gives p = 0 for a perfect correlation of 3 points, whose exact
    p-value is 1/3."""
    from scipy import stats

    result = stats.spearmanr(x, y)
    rho = float(result.statistic)
    if len(x) > EXACT_SPEARMAN_MAX:
        return rho, float(result.pvalue)
    rx, ry = stats.rankdata(x), stats.rankdata(y)
    rx, pairings = rx - rx.mean(), np.array(list(itertools.permutations(ry - ry.mean())))
    scale = np.sqrt(np.sum(rx**2) * np.sum(pairings[0] ** 2))
    if scale == 0:
        return rho, math.nan
    rhos = pairings @ rx / scale
    return rho, float(np.mean(np.abs(rhos) >= abs(rho) - 1e-12))


def trend_rows(results: StudyResults) -> list[dict]:
    """How each statistic of :data:`SCATTER_STATISTICS` changes with Bo, one row per statistic and
    series of the swept keys, from every layer's window value (all seeds):

    - ``slope_per_100_bo`` and ``slope_se``: least-squares line through the layers' values against
      Bo (scipy.stats.linregress), per 100 Bo, with its standard error from the residuals;
    - ``spearman_rho`` and ``spearman_p``: rank correlation with Bo and its two-sided p-value (a
      monotonic trend whether or not it is linear; exact up to EXACT_SPEARMAN_MAX layers, :func:`spearman`);
    - ``first`` and ``last``: the mean over the seeds at the lowest and the highest Bo, their
      difference ``change`` and ``change_in_seed_sd``, that difference over the pooled seed sd
      (the seed sds of every Bo with 2 seeds or more, pooled; NaN without such a Bo).
    NaN where fewer than 3 layers have a finite value (or, for the rank test, all values are equal)."""
    from scipy import stats

    rows = []
    for series, _ in results.series():
        layers = [layer for layer in results.layers if layer.series == series]
        if not layers:
            continue
        for key in SCATTER_STATISTICS:
            points = [(layer.bond_number, layer.metric(key)) for layer in layers]
            points = [(b, v) for b, v in points if math.isfinite(v)]
            row = {**_swept_columns(results, layers[0]), "statistic": key, "n_layers": len(points),
                   "bo_min": math.nan, "bo_max": math.nan, "first": math.nan, "last": math.nan, "change": math.nan,
                   "pooled_seed_sd": math.nan, "change_in_seed_sd": math.nan, "slope_per_100_bo": math.nan,
                   "slope_se": math.nan, "spearman_rho": math.nan, "spearman_p": math.nan}
            bonds = sorted({b for b, _ in points})
            if len(bonds) >= 2:
                first = [v for b, v in points if b == bonds[0]]
                last = [v for b, v in points if b == bonds[-1]]
                row.update(bo_min=bonds[0], bo_max=bonds[-1], first=float(np.mean(first)), last=float(np.mean(last)))
                row["change"] = row["last"] - row["first"]
                groups = [[v for b, v in points if b == bond] for bond in bonds]
                dof = sum(len(g) - 1 for g in groups if len(g) >= 2)
                if dof > 0:
                    pooled = math.sqrt(sum(float(np.var(g, ddof=1)) * (len(g) - 1) for g in groups if len(g) >= 2)
                                       / dof)
                    row["pooled_seed_sd"] = pooled
                    row["change_in_seed_sd"] = row["change"] / pooled if pooled > 0 else math.nan
            if len(points) >= 3 and len(bonds) >= 2:
                x = np.array([b for b, _ in points])
                y = np.array([v for _, v in points])
                fit = stats.linregress(x, y)
                row.update(slope_per_100_bo=100.0 * fit.slope, slope_se=100.0 * fit.stderr)
                if np.ptp(y) > 0:
                    rho, p_value = spearman(x, y)
                    row.update(spearman_rho=rho, spearman_p=p_value)
            rows.append(row)
    return rows


def _write_csv(rows: list[dict], path: Path) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else ["layer"])
    writer.writeheader()
    writer.writerows(rows)
    write_text(path, buffer.getvalue())


def write_tables(results: StudyResults, study_dir: str | Path) -> tuple[Path, ...]:
    """Write layers.csv (one row per layer), strips.csv (one row per strip and layer), scatter.csv
    (the seed and strip scatter of the window statistics per Bo) and trends.csv (their change with Bo)."""
    study_dir = Path(study_dir)
    paths = (study_dir / LAYERS_TABLE, study_dir / STRIPS_TABLE, study_dir / SCATTER_TABLE, study_dir / TRENDS_TABLE)
    for rows, path in zip((layer_rows(results), strip_rows(results), scatter_rows(results), trend_rows(results)),
                          paths):
        _write_csv(rows, path)
    return paths
