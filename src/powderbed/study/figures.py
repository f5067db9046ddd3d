"""The figures of a study (SPEC.md 5), each written as PNG and SVG.

Every figure function takes the :class:`~powderbed.study.tables.StudyResults`
and returns a matplotlib figure. Conventions: quantities against Bo show strip
values as points coloured by the strip's centre x and the global (whole
window) value as a black line; curves of several layers are coloured by Bo
with a Bo colourbar; PDFs of Q_k and Lambda_k are log-linear.

A study that sweeps other scenario keys too (``sweep.keys``) has one *series* per
combination of their values: against Bo each series is its own line (its own colour,
or its own line style where the colour names the quantity), its strips their own
marker; the curves of one Bo differ in marker or line style; legends name the key and
value. Without swept keys there is one series and the figures are as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.colors import Normalize, TwoSlopeNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from powderbed.analysis.profile import WINDOW_FILL_WARNING  # noqa: E402
from powderbed.atomic import write_bytes  # noqa: E402
from powderbed.scenarios.mass_balance import CATEGORIES  # noqa: E402
from powderbed.study.evolution import read_mass_balance, read_profiles  # noqa: E402
from powderbed.study.tables import LayerResult, StudyResults, swept_text  # noqa: E402

FIGURE_DIR = "figures"
PNG_DPI = 130
BO_CMAP = "viridis"
X_CMAP = "plasma"
#: what tells the series of the swept keys apart (cycled): line colours, strip markers, line styles
SERIES_COLOURS = ("k", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")
SERIES_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
SERIES_STYLES = ("-", "--", ":", "-.")

# ---- names of the stored analysis quantities (powderbed.analysis.layer, docs/analysis.md) ----
KEY_PHI, KEY_EXPOSED = "phi", "exposed_fraction"
KEY_PHI_MEAN, KEY_PHI_GAP, KEY_FILL = "phi_mean", "phi_gap", "window_fill"
KEY_SA, KEY_SQ, KEY_SSK, KEY_SKU = "Sa", "Sq", "Ssk", "Sku"          # Sa, Sq in um
KEY_Q_STD, KEY_Q_SKEW, KEY_QP_STD, KEY_QP_SKEW = "Qk_std", "Qk_skew", "Qpk_std", "Qpk_skew"
KEY_Q_GAUSS = ("Qk_gauss_amplitude", "Qk_gauss_mu", "Qk_gauss_sigma")
KEY_E_LAMBDA, KEY_LAMBDA_MLE, KEY_LAMBDA_FIT = "E_Lambda", "lambda_ml", "lambda_fit"
ARR_Q, ARR_QP, ARR_Q_EDGES = "Q_k", "Q_prime_k", "Qk_pdf_edges"
ARR_TRIANGLE_VERTICES = "triangle_vertices_m"   # (K, 3, 2) projected vertex positions (m)
ARR_LAMBDA, ARR_LAMBDA_EDGES = "Lambda_k", "Lambda_pdf_edges"
ARR_ZV, ARR_IN_WINDOW = "z_v_m", "particle_in_window"
ARR_HIST_EDGES, ARR_HIST_PDF = "height_hist_edges_um", "height_hist_pdf"   # um, 1/um


@dataclass(frozen=True)
class FigureFile:
    """A written figure: its name, title, caption and the two files."""

    name: str
    title: str
    caption: str
    png: Path
    svg: Path


def _bo_norm(results: StudyResults) -> Normalize:
    bonds = results.bond_numbers()
    lo, hi = float(bonds.min()), float(bonds.max())
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return Normalize(lo, hi)


def _bo_colourbar(fig: Figure, axes, results: StudyResults) -> None:
    mappable = plt.cm.ScalarMappable(norm=_bo_norm(results), cmap=BO_CMAP)
    bar = fig.colorbar(mappable, ax=axes)
    bar.set_label(f"Bond number Bo (d_ref = {results.reference_diameter_um:.3g} µm)")


def _bo_colour(results: StudyResults, bond: float):
    return plt.get_cmap(BO_CMAP)(_bo_norm(results)(bond))


def _bo_label(results: StudyResults) -> str:
    return f"Bond number Bo (d_ref = {results.reference_diameter_um:.3g} µm)"


def _layer_label(layer: LayerResult, sep: str = ", ") -> str:
    """Bo and gamma of a layer, and its values of the swept keys after ``sep``."""
    label = f"Bo = {layer.bond_number:.3g} (γ = {layer.gamma_mJ_m2:.3g} mJ/m²)"
    return label + (sep + swept_text(layer.swept) if layer.swept else "")


def _series_style(index: int, several: bool) -> dict:
    """Colour, marker and line style of series ``index`` (the first one's when there is one series)."""
    if not several:
        return {"colour": None, "marker": "o", "ls": "-"}
    return {"colour": SERIES_COLOURS[index % len(SERIES_COLOURS)],
            "marker": SERIES_MARKERS[index % len(SERIES_MARKERS)],
            "ls": SERIES_STYLES[index % len(SERIES_STYLES)]}


def _curves(results: StudyResults) -> list[tuple[float, tuple, str, int]]:
    """(Bo, series, legend text, series index) of every distinct curve, Bo ascending, then series.

    The legend text is "Bo = ..." and, with swept keys, their values.
    """
    series = results.series()
    several = len(series) > 1
    curves = []
    for bond in results.bond_numbers():
        for index, (values, text) in enumerate(series):
            if results.layers_at(bond, values):
                curves.append((bond, values, f"Bo = {bond:.3g}" + (f", {text}" if several else ""), index))
    return curves


def _pooled(results: StudyResults, bond: float, key: str, series: tuple | None = None) -> np.ndarray:
    """One distribution of all seeds at one Bo (and series), finite values only (per-particle ones: in the window)."""
    arrays = []
    for layer in results.layers_at(bond, series):
        values = np.ravel(layer.distributions[key])
        if key == ARR_ZV:
            values = values[layer.distributions[ARR_IN_WINDOW]]
        arrays.append(values)
    values = np.concatenate(arrays)
    return values[np.isfinite(values)]


def _versus_bo(ax, results: StudyResults, key: str, scale: float = 1.0, strips: bool = True,
               colour: str = "k", label: str = "global (window)", marker: str = "o"):
    """Strip points coloured by x and the global value per Bo (mean over seeds) as a line; returns the scatter.

    With swept keys, one line per series: a black ``colour`` (one quantity on the axes) becomes the
    series' colour, another colour (several quantities) stays and the series' line style changes;
    each series' strips have their own marker and sit slightly apart along Bo (with a single Bo,
    the series' lines too: side by side at that Bo).
    """
    series = results.series()
    several = len(series) > 1
    span = np.ptp(results.bond_numbers()) or 1.0
    single_bo = len(results.bond_numbers()) == 1
    x_all = [0.5 * (s["x0_mm"] + s["x1_mm"]) for layer in results.layers for s in layer.strips]
    x_lo, x_hi = (min(x_all), max(x_all)) if x_all else (0.0, 1.0)
    scatter = None
    for index, (values, text) in enumerate(series):
        layers = [layer for layer in results.layers if layer.series == values]
        style = _series_style(index, several)
        suffix = f", {text}" if several else ""
        line_colour = style["colour"] if several and colour == "k" else colour
        line_style = style["ls"] if several and colour != "k" else "-"
        dodge = (index - 0.5 * (len(series) - 1)) * 0.04 * span if several else 0.0
        if strips:
            bo, x_mid, value = [], [], []
            for layer in layers:
                for strip in layer.strips:
                    centre = 0.5 * (strip["x0_mm"] + strip["x1_mm"])
                    # spread the strips of one layer slightly along Bo so that they stay visible
                    offset = ((centre - x_lo) / ((x_hi - x_lo) or 1.0) - 0.5) * 0.03 * span
                    bo.append(layer.bond_number + offset + dodge)
                    x_mid.append(centre)
                    value.append(float(strip.get(key, math.nan)) * scale)
            scatter = ax.scatter(bo, value, c=x_mid, cmap=X_CMAP, vmin=x_lo, vmax=x_hi, s=22, zorder=3,
                                 marker=style["marker"], edgecolors="none", label="strips" + suffix)
        bonds = sorted({layer.bond_number for layer in layers})
        per_seed = [(layer.bond_number, layer.metric(key) * scale) for layer in layers]
        means = [np.nanmean([v for b, v in per_seed if b == bond]) for bond in bonds]
        if single_bo:
            bonds = [bond + dodge for bond in bonds]
            per_seed = [(b + dodge, v) for b, v in per_seed]
        ax.plot(bonds, means, color=line_colour, ls=line_style, lw=1.5, marker="_", ms=22, mew=2.5,
                label=label + suffix, zorder=4)
        if len(layers) > len(bonds):
            ax.plot(*zip(*per_seed), ls="none", marker=marker, mfc="none", color=line_colour, ms=5, zorder=4,
                    label=f"{label}{suffix}, each seed")
    ax.set_xlabel(_bo_label(results))
    return scatter


def _x_colourbar(fig: Figure, axes, scatter) -> None:
    if scatter is not None:
        fig.colorbar(scatter, ax=axes).set_label("strip centre x (mm)")


def _log_pdf(ax, values: np.ndarray, edges: np.ndarray, colour, label: str, marker: str = ".") -> None:
    """PDF as in the layer analysis: counts / (all samples x bin width); the line breaks at empty bins."""
    counts, _ = np.histogram(values, bins=edges)
    density = np.where(counts > 0, counts / (max(values.size, 1) * np.diff(edges)), np.nan)
    centres = 0.5 * (edges[1:] + edges[:-1])
    ax.plot(centres, density, color=colour, lw=1.4, marker=marker, ms=5 if marker == "." else 3.5, label=label)


def _curve_marker(index: int, several: bool) -> str:
    """Marker of a PDF curve: the series' marker with swept keys, a dot without."""
    return SERIES_MARKERS[index % len(SERIES_MARKERS)] if several else "."


def _edges(arrays: list[np.ndarray], bins: int) -> np.ndarray:
    """Common bin edges spanning all the arrays."""
    values = np.concatenate(arrays)
    if values.size == 0:
        return np.linspace(0.0, 1.0, bins + 1)
    lo, hi = float(values.min()), float(values.max())
    return np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)


# ---- the figures ----------------------------------------------------------------
def height_maps(results: StudyResults) -> Figure:
    layers = results.first_seed_per_bond()
    maps = []
    for layer in layers:
        z = layer.height_map()[0] * 1e6
        stride = max(1, int(math.ceil(z.shape[0] / 2000)))  # the PNG cannot show more columns anyway
        maps.append((layer, z[::stride, ::stride], layer.extent_mm()))
    z_max = max(float(np.max(z)) for _, z, _ in maps) or 1.0
    x_len = maps[0][2][1] - maps[0][2][0]
    y_len = maps[0][2][3] - maps[0][2][2]
    panel_h = max(1.0, min(3.0, 9.0 * y_len / x_len + 0.6))
    fig, axes = plt.subplots(len(maps), 1, figsize=(10, panel_h * len(maps) + 0.8), squeeze=False,
                             sharex=True, constrained_layout=True)
    for ax, (layer, z, extent) in zip(axes[:, 0], maps):
        image = ax.imshow(z.T, origin="lower", extent=extent, cmap="cividis", vmin=0.0, vmax=z_max,
                          interpolation="nearest", aspect="equal")
        ax.set_title(_layer_label(layer), fontsize=9, loc="left")
        ax.set_ylabel("y (mm)")
    axes[-1, 0].set_xlabel("x (mm)")
    fig.colorbar(image, ax=axes[:, 0].tolist(), shrink=0.9).set_label("free-surface height z_s (µm)")
    return fig


def packing_fraction_vs_bo(results: StudyResults) -> Figure:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), constrained_layout=True)
    scatter = _versus_bo(axes[0], results, KEY_PHI_MEAN)
    axes[0].set_ylabel("packing fraction φ, h_ref = mean surface height (-)")
    _versus_bo(axes[1], results, KEY_PHI_GAP)
    axes[1].set_ylabel("packing fraction φ, h_ref = gap H (-)")
    _versus_bo(axes[2], results, KEY_FILL)
    axes[2].axhline(WINDOW_FILL_WARNING, color="tab:red", ls="--", lw=1,
                    label=f"{WINDOW_FILL_WARNING:g}: below, the window is partly bare")
    axes[2].set_ylabel("share of the window holding a layer (-)")
    axes[2].set_ylim(-0.03, 1.05)
    for ax in axes:
        ax.legend(fontsize=8)
    _x_colourbar(fig, axes, scatter)
    return fig


def qk_maps(results: StudyResults) -> Figure:
    layers = results.first_seed_per_bond()
    chosen = [layers[0]] if len(layers) == 1 else [layers[0], layers[-1]]
    limit = max(float(np.quantile(np.abs(layer.distributions[ARR_Q]), 0.99)) for layer in chosen) or 1.0
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-limit, vmax=limit)
    vertices = [layer.distributions[ARR_TRIANGLE_VERTICES] * 1e3 for layer in chosen]
    x_len = max(float(np.ptp(v[..., 0])) for v in vertices)
    y_len = max(float(np.ptp(v[..., 1])) for v in vertices)
    panel_h = max(1.2, min(3.5, 9.0 * y_len / max(x_len, 1e-9) + 0.7))
    fig, axes = plt.subplots(len(chosen), 1, figsize=(10, panel_h * len(chosen) + 0.8), squeeze=False,
                             constrained_layout=True)
    for ax, layer, verts in zip(axes[:, 0], chosen, vertices):
        polys = PolyCollection(verts, array=layer.distributions[ARR_Q], cmap="RdBu_r", norm=norm,
                               edgecolors="none", rasterized=True)
        ax.add_collection(polys)
        x_lo, x_hi, y_lo, y_hi = layer.extent_mm()
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_aspect("equal")
        extreme = "" if chosen[0].bond_number == chosen[-1].bond_number else (
            "lowest Bo: " if layer is chosen[0] else "highest Bo: ")
        ax.set_title(f"{extreme}{_layer_label(layer)}", fontsize=9, loc="left")
        ax.set_ylabel("y (mm)")
    axes[-1, 0].set_xlabel("x (mm)")
    bar = fig.colorbar(polys, ax=axes[:, 0].tolist(), shrink=0.9, extend="both")
    bar.set_label("Q_k (-): > 0 overpacked, < 0 underpacked")
    return fig


def qk_pdfs(results: StudyResults) -> Figure:
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    curves = _curves(results)
    several = len(results.series()) > 1
    edges = results.layers[0].distributions[ARR_Q_EDGES]
    fine = np.linspace(edges[0], edges[-1], 400)
    for bond, series, label, index in curves:
        colour = _bo_colour(results, bond)
        _log_pdf(ax, _pooled(results, bond, ARR_Q, series), edges, colour, label, _curve_marker(index, several))
        layers = results.layers_at(bond, series)
        amplitude, mu, sigma = (np.nanmean([layer.metric(key) for layer in layers]) for key in KEY_Q_GAUSS)
        if np.isfinite(amplitude) and np.isfinite(mu) and np.isfinite(sigma) and sigma > 0:
            gauss = amplitude * np.exp(-0.5 * ((fine - mu) / sigma) ** 2)
            shown = gauss > 1e-3 * amplitude
            ax.plot(fine[shown], gauss[shown], color=colour, ls="--", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("Q_k (-)")
    ax.set_ylabel("probability density (-)")
    ax.plot([], [], color="grey", ls="--", lw=1, label="Gaussian fit on [Q̄-0.5, Q̄+0.5]")
    ax.legend(fontsize=8)
    _bo_colourbar(fig, ax, results)
    return fig


def qk_moments_vs_bo(results: StudyResults) -> Figure:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for ax, (key, key_prime, quantity) in zip(axes, ((KEY_Q_STD, KEY_QP_STD, "standard deviation (-)"),
                                                      (KEY_Q_SKEW, KEY_QP_SKEW, "skewness (-)"))):
        _versus_bo(ax, results, key, strips=False, colour="tab:blue", label="Q_k", marker="o")
        _versus_bo(ax, results, key_prime, strips=False, colour="tab:red", label="Q'_k (quasi-2D)", marker="s")
        ax.set_ylabel(quantity)
        ax.legend(fontsize=8)
    axes[1].axhline(0.0, color="grey", lw=0.8, ls=":")
    return fig


def height_histograms(results: StudyResults) -> Figure:
    layers = results.first_seed_per_bond()
    picks = sorted({int(round(i)) for i in np.linspace(0, len(layers) - 1, min(4, len(layers)))})
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    peak, top = 0.0, 0.0
    for index in picks:
        layer = layers[index]
        edges = layer.distributions[ARR_HIST_EDGES]
        pdf = layer.distributions[ARR_HIST_PDF]
        exposed = layer.metric(KEY_EXPOSED)
        ax.stairs(pdf, edges, color=_bo_colour(results, layer.bond_number), lw=1.4,
                  label=f"{_layer_label(layer)}; exposed substrate {100 * exposed:.3g} %")
        peak = max(peak, float(pdf[1:].max(initial=0.0)))
        occupied = np.flatnonzero(pdf > 0)
        top = max(top, float(edges[occupied[-1] + 1]) if occupied.size else 0.0)
    # the first bin (z_s = 0, exposed substrate) can dwarf the rest: scale to the layer itself
    if peak > 0:
        ax.set_ylim(0.0, 1.15 * peak)
    ax.set_xlim(0.0, top or None)
    ax.set_xlabel("free-surface height z_s (µm)")
    ax.set_ylabel("probability density (1/µm)")
    ax.legend(fontsize=8, title="y axis scaled to the layer: the z_s = 0 bin may leave it", title_fontsize=7)
    _bo_colourbar(fig, ax, results)
    return fig


def roughness_vs_bo(results: StudyResults) -> Figure:
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True, sharex=True)
    panels = ((KEY_SA, "arithmetic mean height S_a (µm)"), (KEY_SQ, "root-mean-square height S_q (µm)"),
              (KEY_SSK, "skewness S_sk (-)"), (KEY_SKU, "kurtosis S_ku (-)"))
    for ax, (key, label) in zip(axes.ravel(), panels):
        scatter = _versus_bo(ax, results, key)
        ax.set_ylabel(label)
    axes[1, 0].axhline(0.0, color="grey", ls="--", lw=1, label="S_sk = 0 (symmetric)")
    axes[1, 1].axhline(3.0, color="grey", ls="--", lw=1, label="S_ku = 3 (Gaussian)")
    for ax in axes.ravel():
        ax.legend(fontsize=7)
    _x_colourbar(fig, axes.ravel().tolist(), scatter)
    return fig


def zv_distributions(results: StudyResults) -> Figure:
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    curves = _curves(results)
    several = len(results.series()) > 1
    pooled = [_pooled(results, bond, ARR_ZV, series) * 1e6 for bond, series, _, _ in curves]
    edges = _edges(pooled, 50)
    for (bond, _, label, index), values in zip(curves, pooled):
        density, _ = np.histogram(values, bins=edges, density=True)
        ax.stairs(density, edges, color=_bo_colour(results, bond), lw=1.4, label=label,
                  ls=_series_style(index, several)["ls"])
    ax.set_xlabel("Voronoi cell-averaged height z_v (µm)")
    ax.set_ylabel("probability density (1/µm)")
    ax.legend(fontsize=8)
    _bo_colourbar(fig, ax, results)
    return fig


def lambda_pdfs(results: StudyResults) -> Figure:
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    curves = _curves(results)
    several = len(results.series()) > 1
    edges = results.layers[0].distributions[ARR_LAMBDA_EDGES]
    fine = np.linspace(0.0, edges[-1], 200)
    for bond, series, label, index in curves:
        colour = _bo_colour(results, bond)
        _log_pdf(ax, _pooled(results, bond, ARR_LAMBDA, series), edges, colour, label, _curve_marker(index, several))
        rate = np.nanmean([layer.metric(KEY_LAMBDA_MLE) for layer in results.layers_at(bond, series)])
        if np.isfinite(rate) and rate > 0:
            ax.plot(fine, rate * np.exp(-rate * fine), color=colour, ls="--", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("normalised Dirichlet energy per triangle Λ_k (-)")
    ax.set_ylabel("probability density (-)")
    ax.plot([], [], color="grey", ls="--", lw=1, label="λ e^(-λΛ), λ by maximum likelihood")
    ax.legend(fontsize=8)
    _bo_colourbar(fig, ax, results)
    return fig


def dirichlet_vs_bo(results: StudyResults) -> Figure:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    _versus_bo(axes[0], results, KEY_E_LAMBDA, strips=False, label="E_Λ (window)")
    axes[0].set_ylabel("total Dirichlet energy E_Λ = ½ Σ Λ_k (-)")
    _versus_bo(axes[1], results, KEY_LAMBDA_MLE, strips=False, colour="tab:blue", label="maximum likelihood")
    _versus_bo(axes[1], results, KEY_LAMBDA_FIT, strips=False, colour="tab:orange", marker="s",
               label="log-linear histogram fit")
    axes[1].set_ylabel("exponential rate λ of P(Λ) (-)")
    for ax in axes:
        ax.legend(fontsize=8)
    return fig


#: colours of the mass-balance categories (powderbed.scenarios.mass_balance)
BALANCE_COLOURS = {"layer": "tab:green", "under_blade": "tab:olive", "heap": "tab:brown",
                   "removed_x_min": "tab:blue", "removed_x_max": "tab:purple", "removed_z_min": "tab:grey",
                   "removed_other": "k"}


def _panel_grid(n: int, columns: int, width: float, height: float):
    rows = max(1, math.ceil(n / columns))
    fig, axes = plt.subplots(rows, min(columns, max(n, 1)), figsize=(width, height * rows), squeeze=False,
                             constrained_layout=True)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def mass_balance(results: StudyResults) -> Figure:
    fig, axes = _panel_grid(len(results.layers), 3, 14, 3.0)
    for ax, layer in zip(axes, results.layers):
        ax.set_title(f"{_layer_label(layer)}, seed {layer.seed}", fontsize=8)
        balance = read_mass_balance(layer.directory.parent)
        if balance is None:
            ax.text(0.5, 0.5, "mass balance not in this run's log.csv", ha="center", va="center",
                    transform=ax.transAxes, fontsize=8)
            continue
        volumes = np.array([balance[f"{c}_volume_mm3"] for c in CATEGORIES])
        total = volumes.sum(axis=0)
        share = volumes / np.where(total > 0, total, 1.0)
        ax.stackplot(balance["time_s"], share, colors=[BALANCE_COLOURS[c] for c in CATEGORIES],
                     labels=[c.replace("_", " ") for c in CATEGORIES])
        ax.set_xlim(balance["time_s"][0], balance["time_s"][-1])
        ax.set_ylim(0, 1)
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("share of the powder volume (-)")
    handles, labels = next((ax.get_legend_handles_labels() for ax in axes if ax.get_legend_handles_labels()[0]),
                           ([], []))
    if handles:
        fig.legend(handles[::-1], labels[::-1], loc="outside right center", fontsize=8)
    return fig


def layer_profiles(results: StudyResults) -> Figure:
    layers = results.first_seed_per_bond()
    fig, axes = plt.subplots(len(layers), 3, figsize=(15, 2.6 * len(layers) + 0.6), squeeze=False,
                             constrained_layout=True)
    for row, layer in zip(axes, layers):
        data = read_profiles(layer.directory)
        row[0].set_ylabel(f"{_layer_label(layer, sep=chr(10))}\nφ, h_ref = mean (-)", fontsize=8)
        row[1].set_ylabel("mean surface height (µm)")
        row[2].set_ylabel("z_95 surface height (µm)")
        if data is None:
            row[0].text(0.5, 0.5, "no profiles stored for this layer", ha="center", va="center",
                        transform=row[0].transAxes, fontsize=8)
            continue
        x_mm = 0.5e3 * (data["x0_m"] + data["x1_m"])
        times = data["time_s"]
        norm = Normalize(float(np.nanmin(times)), float(np.nanmax(times)) if len(times) > 1 else 1.0)
        cmap = plt.get_cmap("cividis")
        for k, t in enumerate(times):
            final = k == len(times) - 1
            style = {"color": "k", "lw": 1.8, "zorder": 3} if final else {"color": cmap(norm(t)), "lw": 0.9}
            row[0].plot(x_mm, data["phi_mean"][k], **style)
            row[1].plot(x_mm, data["z_mean_m"][k] * 1e6, **style)
            row[2].plot(x_mm, data["z95_m"][k] * 1e6, **style)
        row[0].plot(x_mm, data["phi_gap"][-1], color="k", ls="--", lw=1, label="final, h_ref = gap")
        row[0].plot([], [], color="k", lw=1.8, label=f"final (t = {times[-1]:.3g} s)")
        row[0].legend(fontsize=7)
        for ax in row:
            ax.axvspan(*data["window_x_mm"], color="0.9", zorder=0)
            ax.set_xlim(1e3 * data["x0_m"][0], 1e3 * data["x1_m"][-1])
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=row).set_label("time t (s)")
    for ax in axes[-1]:
        ax.set_xlabel("x (mm); analysis window shaded")
    return fig


#: (file name, title, caption, function), in the order of SPEC.md 5
FIGURES: list[tuple[str, str, str, Callable[[StudyResults], Figure]]] = [
    ("height_maps", "Layer height maps",
     "Free-surface height z_s(x, y) of the deposited layer for each Bond number (first seed).", height_maps),
    ("phi_vs_bo", "Packing fraction vs Bo",
     "Packing fraction φ with the box up to each region's mean surface height (left, SPEC 4.1 default) and up to "
     "the tool gap (middle), and the share of the window that holds a layer (right; below the dashed line the "
     "window is partly bare substrate and its statistics mix layer and bare substrate): strips as points "
     "coloured by their centre x, the whole window as a line (mean over seeds).", packing_fraction_vs_bo),
    ("qk_maps", "Q_k maps",
     "Delaunay triangles coloured by the local anisotropy Q_k for the lowest and the highest Bond number.", qk_maps),
    ("qk_pdfs", "Q_k distributions",
     "Probability density of Q_k (log-linear) for every Bond number, with the Gaussian fitted on "
     "[Q̄-0.5, Q̄+0.5] (dashed).", qk_pdfs),
    ("qk_moments_vs_bo", "Q_k and Q'_k moments vs Bo",
     "Standard deviation and skewness of Q_k and of the quasi-2D corrected Q'_k against the Bond number.",
     qk_moments_vs_bo),
    ("zs_histograms", "Height histograms",
     "Histograms of z_s for selected Bond numbers; the first bin holds the exposed substrate (z_s = 0).",
     height_histograms),
    ("roughness_vs_bo", "Roughness vs Bo",
     "ISO 25178 S_a, S_q, S_sk, S_ku: strips as points coloured by x, the whole window as a line, "
     "reference lines S_sk = 0 and S_ku = 3.", roughness_vs_bo),
    ("zv_distributions", "z_v distributions",
     "Distribution of the Voronoi cell-averaged heights z_v for every Bond number.", zv_distributions),
    ("lambda_pdfs", "Λ_k distributions",
     "Probability density of the per-triangle Dirichlet energy Λ_k (log-linear) with the exponential "
     "λ e^(-λΛ) (dashed).", lambda_pdfs),
    ("dirichlet_vs_bo", "Dirichlet energy vs Bo",
     "Total normalised Dirichlet energy E_Λ and the exponential rate λ (maximum likelihood and histogram "
     "fit) against the Bond number.", dirichlet_vs_bo),
    ("mass_balance", "Mass balance over time",
     "Where the powder is, as shares of its solid volume, for every layer: in the layer behind the blade, "
     "under the blade, in the heap in front of it, removed behind x = 0 (through the gap), past x = L, or "
     "below the substrate (log.csv of each run).", mass_balance),
    ("layer_profiles", "Layer formation: profiles along x over time",
     "For each Bond number (first seed), the profile along the substrate of φ (box up to the bin's mean "
     "surface height), of the mean surface height and of its 95th percentile z_95, in bins of L/40, from the "
     "run's snapshots (colour: time) and the final state (black; dashed: φ with h_ref = gap). The analysis "
     "window is shaded: a steady profile over it, and no change between the last snapshots, mean the "
     "window samples a finished, uniform layer.", layer_profiles),
]


def render_figures(results: StudyResults, out_dir: str | Path) -> list[FigureFile]:
    """Write every figure of FIGURES as out_dir/<name>.png and .svg; returns them in order."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    # a fixed hash salt and no date make the SVGs byte-identical when the same tables are re-rendered
    with plt.rc_context({"svg.fonttype": "none", "font.size": 9, "svg.hashsalt": "powderbed"}):
        for name, title, caption, function in FIGURES:
            fig = function(results)
            fig.suptitle(title, fontsize=11)
            png, svg = out_dir / f"{name}.png", out_dir / f"{name}.svg"
            write_bytes(png, lambda fh: fig.savefig(fh, format="png", dpi=PNG_DPI))
            write_bytes(svg, lambda fh: fig.savefig(fh, format="svg", metadata={"Date": None}))
            plt.close(fig)
            written.append(FigureFile(name, title, caption, png, svg))
    return written
