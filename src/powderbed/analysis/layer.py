"""Full analysis of one deposited layer (SPEC 4): every metric, globally and per strip.

    opts = AnalysisOptions()                  # SPEC 4 defaults
    res = analyze_layer(frame, opts)          # LayerAnalysis
    write_layer_analysis(res, out_dir)        # metrics.json/csv, strips.csv, distributions.npz, ...

Each strip is treated as an analysis window of its own: its packing box, its
grid points, the triangles whose three vertices lie in it, and its own
normalisations (mean triangle area, variance of z_v). The tessellation and the
centroid vectors are computed once for the whole window (with its margin).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from powderbed import __version__
from powderbed.provenance import provenance
from powderbed.atomic import write_bytes, write_text
from powderbed.analysis.anisotropy import anisotropy, distribution_statistics, histogram_pdf
from powderbed.analysis.density import solid_volume_in_box
from powderbed.analysis.profile import filled_fraction
from powderbed.analysis.dirichlet import (cell_mean_heights, cotangent_energies, exponential_rate_fit,
                                          exponential_rate_mle)
from powderbed.analysis.roughness import EXTRA_ISO_PARAMETERS, extra_iso_parameters, height_histogram, height_parameters
from powderbed.analysis.surface import HeightMap, height_map
from powderbed.analysis.voronoi import Tessellation, tessellate
from powderbed.io.frame import ParticleFrame

UM = 1e-6
MM = 1e-3

#: units of the global and strip metrics (those not listed are dimensionless counts or ratios)
METRIC_UNITS = {
    "x0_mm": "mm", "x1_mm": "mm", "h_ref_um": "um", "V_solid_mm3": "mm^3", "z_mean_um": "um",
    "Sa": "um", "Sq": "um", "Sp": "um", "Sv": "um", "Sz": "um",
    "A_mean_um2": "um^2", "zv_mean_um": "um", "sigma2_zv_um2": "um^2",
    "Sdq": "1", "Sdr": "%", "Sal": "um", "Str": "1", "Spd": "1/um^2", "Spc": "1/um",
    "Sk": "um", "Spk": "um", "Svk": "um", "Vmp": "um^3/um^2", "Vvv": "um^3/um^2",
}


class AnalysisOptions(BaseModel):
    """Parameters of the layer analysis (SPEC 4); units in the field names."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    window_x_mm: tuple[float, float] = Field((0.0, 7.0), description="analysis window along x (mm), full width in y")
    strip_length_mm: float = Field(1.0, gt=0, description="strip length along x (mm); the last strip may be shorter")
    grid_um: float = Field(1.0, gt=0, description="height-map grid spacing (um), adjusted to fit whole cells")
    h_ref: Literal["mean", "gap", "max"] = Field("mean", description="top of the packing box of phi: the mean "
                                                 "surface height of each region (SPEC 4.1), the tool gap, or "
                                                 "the maximum surface height; phi_mean and phi_gap are always "
                                                 "computed too")
    gap_um: float = Field(100.0, gt=0, description="tool gap H (um), the packing-box height for h_ref='gap'")
    substrate_z_um: float = Field(0.0, description="substrate height (um); heights and boxes start there")
    margin_um: float = Field(200.0, ge=0, description="band outside the window in x whose particles are tessellated")
    fill_bin_um: float = Field(100.0, gt=0, description="bin length along x of the window-filling diagnostic (um)")
    fill_min_coverage: float = Field(0.1, gt=0, le=1, description="covered share of a bin's grid points from "
                                     "which the bin counts as holding a layer (window_fill)")
    height_bin_um: float = Field(1.0, gt=0, description="bin width of the z_s histogram (um)")
    height_max_um: float = Field(300.0, gt=0, description="upper end of the z_s histogram (um)")
    qk_pdf_range: tuple[float, float] = Field((-5.0, 5.0), description="range of the Q_k and Q'_k PDF bins")
    qk_bin_width: float = Field(0.1, gt=0, description="bin width of the Q_k and Q'_k PDFs")
    gauss_half_width: float = Field(0.5, gt=0, description="Gaussian fit over [mean - w, mean + w]")
    tail_threshold: float = Field(-1.0, description="exponential tail fit for Q_k below this value")
    lambda_pdf_max: float = Field(10.0, gt=0, description="upper end of the Lambda_k PDF bins")
    lambda_bin_width: float = Field(0.2, gt=0, description="bin width of the Lambda_k PDF")
    include_extra_iso: bool = Field(False, description="add the surfalize ISO 25178 parameters below")
    extra_iso_parameters: tuple[str, ...] = Field(("Sdq", "Sdr", "Sal", "Str"),
                                                  description="surfalize parameters added when include_extra_iso")

    @field_validator("window_x_mm", "qk_pdf_range")
    @classmethod
    def _increasing(cls, value: tuple[float, float], info) -> tuple[float, float]:
        if not (math.isfinite(value[0]) and math.isfinite(value[1]) and value[1] > value[0]):
            raise ValueError(f"{info.field_name} must be (low, high) with high > low, got {value}")
        return value

    @field_validator("extra_iso_parameters")
    @classmethod
    def _known_iso(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        unknown = [v for v in value if v not in EXTRA_ISO_PARAMETERS]
        if unknown:
            raise ValueError(f"unknown ISO parameter(s) {unknown}; choose from {list(EXTRA_ISO_PARAMETERS)}")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> AnalysisOptions:
        width_mm = self.window_x_mm[1] - self.window_x_mm[0]
        if self.strip_length_mm > width_mm * (1 + 1e-9):
            raise ValueError(f"strip_length_mm = {self.strip_length_mm} exceeds the window width {width_mm} mm")
        if self.grid_um * UM > width_mm * MM:
            raise ValueError(f"grid_um = {self.grid_um} is coarser than the window width {width_mm} mm")
        return self

    def strips_mm(self) -> list[tuple[float, float]]:
        """(x0, x1) of the strips (mm): consecutive strip_length_mm pieces, the last one cut at the window end."""
        x_from, x_to = self.window_x_mm
        n = max(int(math.ceil((x_to - x_from) / self.strip_length_mm - 1e-9)), 1)
        edges = [x_from + k * self.strip_length_mm for k in range(n)] + [x_to]
        return list(zip(edges[:-1], edges[1:]))


@dataclass
class LayerAnalysis:
    """Result of `analyze_layer`.

    Attributes:
        global_metrics: metric name -> value over the whole window (units: METRIC_UNITS, docs/analysis.md).
        strip_metrics: one dict per strip, with x0_mm, x1_mm and the same metrics.
        distributions: name -> array (per-triangle, per-particle values, histograms; docs/analysis.md).
        height_map: the free surface z_s over the window.
        options: the parameters used.
        timings_s: wall time of each stage (s).
        source: provenance of the input (frame metadata).
    """

    global_metrics: dict[str, float]
    strip_metrics: list[dict[str, float]]
    distributions: dict[str, np.ndarray]
    height_map: HeightMap
    options: AnalysisOptions
    timings_s: dict[str, float] = field(default_factory=dict)
    source: dict = field(default_factory=dict)


def _checked_input(frame: ParticleFrame, opts: AnalysisOptions) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Validated (positions with y wrapped, radii, y_lo, period); ValueError naming the problem."""
    frame.validate()
    box = frame.box
    if len(frame) == 0:
        raise ValueError("the configuration holds no particles")
    if not box.periodic[1]:
        raise ValueError("the layer analysis needs a box periodic in y (SPEC 3); "
                         "mark y periodic, e.g. --box with periodic y when reading the file")
    positions = frame.positions.copy()
    # Along x, particles beyond the substrate ends (e.g. behind the blade's start) are real
    # neighbours of the window's edge cells; along z, a particle outside the box means a wrong
    # box or wrong units.
    if not box.periodic[2]:
        tol = 1e-9 * box.lengths[2]
        outside = (positions[:, 2] < box.lo[2] - tol) | (positions[:, 2] > box.hi[2] + tol)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise ValueError(f"{int(outside.sum())} particle(s) lie outside the box along z "
                             f"[{box.lo[2]}, {box.hi[2]}] m, e.g. id {frame.ids[i]} at {positions[i]}; "
                             "pass the right box (or units) for this file")
    y_lo, period = float(box.lo[1]), float(box.lengths[1])
    positions[:, 1] = y_lo + np.mod(positions[:, 1] - y_lo, period)
    x_from, x_to = (v * MM for v in opts.window_x_mm)
    tol = 1e-9 * box.lengths[0]
    if x_from < box.lo[0] - tol or x_to > box.hi[0] + tol:
        raise ValueError(f"window_x_mm = {opts.window_x_mm} is not inside the box x = "
                         f"[{box.lo[0] / MM:g}, {box.hi[0] / MM:g}] mm; choose a window inside it "
                         "(the default 0-7 mm suits the 10 mm reference slice)")
    diameter = 2.0 * float(frame.radii.max())
    if x_to - x_from < diameter:
        raise ValueError(f"the window ({(x_to - x_from) / MM:g} mm) is narrower than the largest particle "
                         f"({diameter / MM:g} mm); widen window_x_mm")
    if opts.strip_length_mm * MM < diameter:
        raise ValueError(f"strip_length_mm = {opts.strip_length_mm} is shorter than the largest particle "
                         f"({diameter / MM:g} mm)")
    if opts.grid_um * UM > period:
        raise ValueError(f"grid_um = {opts.grid_um} is coarser than the box width {period / UM:g} um")
    n_window = int(np.count_nonzero((positions[:, 0] >= x_from) & (positions[:, 0] <= x_to)))
    if n_window < 3:
        raise ValueError(f"the window x = {opts.window_x_mm} mm holds {n_window} particle centre(s); "
                         "the analysis needs at least 3 (is the window on the deposited layer?)")
    return positions, frame.radii, y_lo, period


def _roughness_metrics(z: np.ndarray, dx: float, dy: float, opts: AnalysisOptions) -> dict[str, float]:
    params = height_parameters(z)
    out = {"z_mean_um": params.pop("z_mean") / UM}
    out.update({k: (v if k in ("Ssk", "Sku") else v / UM) for k, v in params.items()})
    out["exposed_fraction"] = float(np.count_nonzero(z <= 0.0) / z.size)
    if opts.include_extra_iso:
        out.update(extra_iso_parameters(z / UM, dx / UM, dy / UM, opts.extra_iso_parameters))
    return out


@dataclass(frozen=True)
class _LayerFields:
    """What the window analysis computes once and every region (window, strips) reads."""

    positions: np.ndarray  # (N, 3) m, y wrapped
    radii: np.ndarray  # (N,) m
    y_lo: float  # m
    period: float  # m
    heights: HeightMap
    tess: Tessellation
    q: dict[str, np.ndarray]  # anisotropy() output for the kept triangles, plus "A_mean"
    z_v: np.ndarray  # (M,) m, per tessellated particle
    cot_energy: np.ndarray  # (K,) m^2: sum of cot * (z_v difference)^2 per triangle
    qk_edges: np.ndarray
    lambda_edges: np.ndarray


def _region_metrics(f: _LayerFields, x_from: float, x_to: float, opts: AnalysisOptions):
    """(metrics, Q_k, Q'_k, Lambda_k) of the region x in [x_from, x_to] (m), with its own normalisations."""
    heights, tess, q = f.heights, f.tess, f.q
    positions, radii, y_lo, period = f.positions, f.radii, f.y_lo, f.period
    z = heights.z[heights.columns(x_from, x_to)]
    metrics = _roughness_metrics(z, heights.dx, heights.dy, opts)

    substrate = opts.substrate_z_um * UM

    def box(h_ref: float) -> tuple[float, float]:
        """(V_solid, phi) of the region's box of height h_ref."""
        if not h_ref > 0:  # a bare region with h_ref = mean or max surface height: no box to fill
            return 0.0, float("nan")
        lo = (x_from, y_lo, substrate)
        hi = (x_to, y_lo + period, substrate + h_ref)
        v_solid = solid_volume_in_box(positions, radii, lo, hi, period_y=period)
        return v_solid, v_solid / ((x_to - x_from) * period * h_ref)

    heights_ref = {"gap": opts.gap_um * UM, "mean": float(z.mean()), "max": float(z.max())}
    boxes = {key: box(h) for key, h in heights_ref.items() if key in ("mean", "gap", opts.h_ref)}
    v_solid, phi = boxes[opts.h_ref]
    metrics.update({"phi": phi, "h_ref_um": heights_ref[opts.h_ref] / UM, "V_solid_mm3": v_solid / MM**3,
                    "phi_mean": boxes["mean"][1], "phi_gap": boxes["gap"][1],
                    "window_fill": filled_fraction(z, heights.dx, opts.fill_bin_um * UM, opts.fill_min_coverage)})

    sites_x = tess.sites[:, 0]
    in_region = (sites_x >= x_from) & (sites_x <= x_to)
    metrics["n_particles"] = int(np.count_nonzero(in_region))
    tri_x = tess.vertices[:, :, 0]
    tri_in = np.all((tri_x >= x_from) & (tri_x <= x_to), axis=1)
    metrics["n_triangles"] = int(np.count_nonzero(tri_in))
    area = q["area_m2"][tri_in]
    region_mean_area = float(area.mean()) if area.size else float("nan")
    metrics["A_mean_um2"] = region_mean_area / UM**2
    # Q_k scales as 1 / A_mean: renormalise the window values by the region's own mean area
    scale = q["A_mean"] / region_mean_area
    q_k = q["Q_k"][tri_in] * scale
    q_prime = q["Q_prime_k"][tri_in] * scale
    for prefix, values in (("Qk", q_k), ("Qpk", q_prime)):
        stats = distribution_statistics(values, f.qk_edges, opts.gauss_half_width, opts.tail_threshold)
        metrics.update({f"{prefix}_{k}": v for k, v in stats.items()})

    zv_region = f.z_v[in_region]
    zv_region = zv_region[np.isfinite(zv_region)]
    variance = float(zv_region.var()) if zv_region.size else float("nan")
    metrics["zv_mean_um"] = float(zv_region.mean()) / UM if zv_region.size else float("nan")
    metrics["sigma2_zv_um2"] = variance / UM**2
    lam = f.cot_energy[tri_in] / (2.0 * variance) if variance > 0 else np.full(int(tri_in.sum()), np.nan)
    lam_ok = lam[np.isfinite(lam)]
    metrics["E_Lambda"] = float(0.5 * lam_ok.sum()) if lam_ok.size else float("nan")
    metrics["Lambda_mean"] = float(lam_ok.mean()) if lam_ok.size else float("nan")
    metrics["lambda_ml"] = exponential_rate_mle(lam_ok)
    metrics["lambda_fit"] = exponential_rate_fit(lam_ok, f.lambda_edges) if lam_ok.size else float("nan")
    return metrics, q_k, q_prime, lam


def analyze_layer(frame: ParticleFrame, opts: AnalysisOptions | None = None) -> LayerAnalysis:
    """Every SPEC 4 metric of a layer, for the whole window and for each strip.

    Args:
        frame: final configuration (centres, radii, box periodic in y), SI units.
        opts: analysis parameters (default: SPEC 4 defaults).

    Raises:
        ValueError naming the problem for unusable input (NaN coordinates, particles outside the
        box, an empty window or one narrower than a particle, ...).
    """
    opts = opts or AnalysisOptions()
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[stage] = now - clock
        clock = now

    positions, radii, y_lo, period = _checked_input(frame, opts)
    x_from, x_to = (v * MM for v in opts.window_x_mm)
    lap("validate")

    heights = height_map(positions, radii, (x_from, x_to), (y_lo, y_lo + period), opts.grid_um * UM,
                         substrate_z=opts.substrate_z_um * UM)
    lap("height_map")

    tess = tessellate(positions[:, :2], (x_from, x_to), (y_lo, y_lo + period), opts.margin_um * UM)
    if tess.triangles.shape[0] == 0:
        raise ValueError(f"no Delaunay triangle has all three vertices in the window x = {opts.window_x_mm} mm")
    lap("tessellation")

    tri_particles = tess.particles[tess.triangles]
    q = anisotropy(tess.vertices, tess.centroid_offset[tess.triangles], radii[tri_particles])
    q["A_mean"] = float(q["area_m2"].mean())
    lap("anisotropy")

    z_v, cell_points = cell_mean_heights(tess, heights)
    cot_energy = cotangent_energies(tess.vertices, z_v[tess.triangles])
    lap("cell_heights")

    qk_edges = np.arange(opts.qk_pdf_range[0], opts.qk_pdf_range[1] + 0.5 * opts.qk_bin_width, opts.qk_bin_width)
    lambda_edges = np.arange(0.0, opts.lambda_pdf_max + 0.5 * opts.lambda_bin_width, opts.lambda_bin_width)
    fields = _LayerFields(positions=positions, radii=radii, y_lo=y_lo, period=period, heights=heights, tess=tess,
                          q=q, z_v=z_v, cot_energy=cot_energy, qk_edges=qk_edges, lambda_edges=lambda_edges)
    global_metrics, q_k, q_prime, lam = _region_metrics(fields, x_from, x_to, opts)
    global_metrics["n_triangles_dropped_edge"] = tess.n_dropped_edge
    global_metrics["grid_dx_um"] = heights.dx / UM
    global_metrics["grid_dy_um"] = heights.dy / UM
    lap("global_metrics")

    strip_metrics = []
    for s0, s1 in opts.strips_mm():
        metrics, *_ = _region_metrics(fields, s0 * MM, s1 * MM, opts)
        strip_metrics.append({"x0_mm": s0, "x1_mm": s1, **metrics})
    lap("strip_metrics")

    height_edges, height_pdf = height_histogram(heights.z, opts.height_bin_um * UM, opts.height_max_um * UM)
    distributions = {
        "triangles": tri_particles.astype(np.int64),
        "triangle_vertices_m": tess.vertices,
        "triangle_area_m2": q["area_m2"],
        "Q_k": q_k,
        "Q_prime_k": q_prime,
        "union_area_m2": q["union_area_m2"],
        "disc_area_sum_m2": q["disc_area_sum_m2"],
        "Lambda_k": lam,
        "particle_index": tess.particles.astype(np.int64),
        "particle_xy_m": tess.sites,
        "particle_in_window": (tess.sites[:, 0] >= x_from) & (tess.sites[:, 0] <= x_to),
        "C_m": tess.centroid_offset,
        "cell_area_m2": tess.cell_area,
        "z_v_m": z_v,
        "cell_grid_points": cell_points,
        "height_hist_edges_um": height_edges / UM,
        "height_hist_pdf": height_pdf * UM,
        "Qk_pdf_edges": qk_edges,
        "Qk_pdf": histogram_pdf(q_k, qk_edges)[0],
        "Qpk_pdf": histogram_pdf(q_prime, qk_edges)[0],
        "Lambda_pdf_edges": lambda_edges,
        "Lambda_pdf": histogram_pdf(lam[np.isfinite(lam)], lambda_edges)[0],
    }
    lap("distributions")
    return LayerAnalysis(global_metrics=global_metrics, strip_metrics=strip_metrics, distributions=distributions,
                         height_map=heights, options=opts, timings_s=timings, source=dict(frame.metadata))


def _json_safe(value):
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_safe(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (str, int)) or value is None:
        return value
    return str(value)


def _csv_text(rows: list[dict], columns: list[str]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if isinstance(row.get(k), float) and not math.isfinite(row[k]) else row.get(k))
                         for k in columns})
    return buffer.getvalue()


def write_layer_analysis(res: LayerAnalysis, out_dir: str | os.PathLike, figures: bool = True) -> dict[str, Path]:
    """Write the results of `analyze_layer` into out_dir; returns name -> path of what was written.

    Files: metrics.json (parameters, version, units, global and strip metrics), metrics.csv
    (metric, value, unit), strips.csv (one row per strip), distributions.npz, height_map.npz
    (z_m float32 (nx, ny), x0_m, y0_m, dx_m, dy_m) and, with figures, figures/*.png.
    Each file is written to a temporary name and renamed, so readers never see half a file.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    document = {
        "powderbed_version": __version__,
        "provenance": provenance(),
        "analysis": "SPEC 4 layer analysis",
        "options": res.options.model_dump(),
        "units": METRIC_UNITS,
        "source": res.source,
        "global": res.global_metrics,
        "strips": res.strip_metrics,
        "timings_s": res.timings_s,
    }
    written["metrics.json"] = out / "metrics.json"
    write_text(written["metrics.json"], json.dumps(_json_safe(document), indent=2) + "\n")

    rows = [{"metric": k, "value": v, "unit": METRIC_UNITS.get(k, "1")} for k, v in res.global_metrics.items()]
    written["metrics.csv"] = out / "metrics.csv"
    write_text(written["metrics.csv"], _csv_text(rows, ["metric", "value", "unit"]))

    columns = list(res.strip_metrics[0].keys()) if res.strip_metrics else ["x0_mm", "x1_mm"]
    written["strips.csv"] = out / "strips.csv"
    write_text(written["strips.csv"], _csv_text(res.strip_metrics, columns))

    written["distributions.npz"] = out / "distributions.npz"
    write_bytes(written["distributions.npz"], lambda fh: np.savez_compressed(fh, **res.distributions))

    hm = res.height_map
    written["height_map.npz"] = out / "height_map.npz"
    write_bytes(written["height_map.npz"], lambda fh: np.savez(
        fh, z_m=hm.z.astype(np.float32), x0_m=hm.x0, y0_m=hm.y0, dx_m=hm.dx, dy_m=hm.dy))

    if figures:
        from powderbed.analysis.figures import layer_figures

        written.update(layer_figures(res, out / "figures", write_bytes))
    return written


def read_layer_analysis(out_dir: str | os.PathLike) -> LayerAnalysis:
    """Read back what `write_layer_analysis` wrote into out_dir (figures aside)."""
    out = Path(out_dir)
    try:
        document = json.loads((out / "metrics.json").read_text())
        with np.load(out / "distributions.npz") as npz:
            distributions = {k: npz[k] for k in npz.files}
        with np.load(out / "height_map.npz") as npz:
            heights = HeightMap(z=npz["z_m"].astype(np.float64), x0=float(npz["x0_m"]), y0=float(npz["y0_m"]),
                                dx=float(npz["dx_m"]), dy=float(npz["dy_m"]))
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{out} is not a complete layer analysis: {exc.filename} is missing") from None

    def metrics(row: dict) -> dict[str, float]:
        return {k: (float("nan") if v is None else v) for k, v in row.items()}

    return LayerAnalysis(global_metrics=metrics(document["global"]),
                         strip_metrics=[metrics(row) for row in document["strips"]],
                         distributions=distributions, height_map=heights,
                         options=AnalysisOptions(**document["options"]), timings_s=document.get("timings_s", {}),
                         source=document.get("source", {}))
