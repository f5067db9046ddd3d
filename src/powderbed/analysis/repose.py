"""Angle of repose of a heap: its free-surface profile h(x) and straight-line fits to its two flanks.

The heap rests on the substrate z = 0 and is quasi-2D (periodic in y), so its surface is a
profile along x.  :func:`surface_profile` digitises it in bins of width ``bin_width``: h_k is
the highest point of any particle's projected disc (its x-z cross-section through the centre,
all y together) within bin k, 0 where no particle reaches the bin.  :func:`fit_flanks`
fits h = a + s x by least squares to each flank between the fractions ``flank_range`` (e.g.
20-80 %) of the heap height H = max h: the left flank is the run of bins that climbs from the
last bin below f_lo H to the first bin at or above f_hi H, scanning from the left; the right
flank the same from the right.  A stray particle far from the heap (below f_hi H) therefore
never enters a fit.  The angle of a flank is atan(|s|); its uncertainty is the least-squares
standard error of s, sigma_s = sqrt(sum(res^2) / (n - 2) / sum((x - mean x)^2)), carried to the
angle as sigma_s / (1 + s^2).  The heap's angle is the mean of the two flanks, with the
uncertainty 0.5 sqrt(sigma_l^2 + sigma_r^2) of that mean; the difference between the flanks is
reported beside it (an asymmetric heap shows it there, not in the fit error).

Lengths in m, angles in degrees.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class FlankFit:
    """Least-squares line h = intercept + slope x through one flank.

    ``angle_deg``: atan(|slope|); ``angle_uncertainty_deg``: its standard error;
    ``n_points``: bins in the fit; ``x_range_m``: (first, last) bin centre fitted (m);
    ``residual_rms_m``: rms distance of the bins from the line (m).  With fewer than
    ``min_points`` bins the angle is NaN and ``steeper_than_deg`` is what the profile still
    tells: the flank rises from f_lo H to f_hi H within n + 1 bins, so its angle is at least
    atan((f_hi - f_lo) H / ((n + 1) bin)) (a cohesive column that stands after release);
    NaN when the fit succeeded.
    """

    side: str
    slope: float
    intercept_m: float
    angle_deg: float
    angle_uncertainty_deg: float
    n_points: int
    x_range_m: tuple[float, float]
    residual_rms_m: float
    steeper_than_deg: float = math.nan

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ReposeFit:
    """Both flank fits of a heap and its mean angle.

    ``angle_deg``: mean of the two flank angles; ``angle_uncertainty_deg``: the standard
    error of that mean from the two fits; ``flank_difference_deg``: left - right;
    ``heap_height_m``: H = max h; ``apex_x_m``: x of the highest bin; ``flank_range``: the
    fractions of H fitted; ``min_height_m``: the lowest H that counts as a heap.

    ``status``: ``"fitted"`` (both flanks fitted), ``"too steep"`` (a flank rises within fewer
    than ``min_points`` bins: ``steeper_than_deg`` bounds the angle from below), ``"no heap"``
    (H below ``min_height_m``: the powder spread into a layer, no angle; a powder that flows
    almost like a liquid).
    """

    left: FlankFit
    right: FlankFit
    heap_height_m: float
    apex_x_m: float
    flank_range: tuple[float, float]
    bin_width_m: float
    min_height_m: float = 0.0

    @property
    def status(self) -> str:
        if not self.heap_height_m >= self.min_height_m or self.heap_height_m <= 0:
            return "no heap"
        if math.isnan(self.left.angle_deg) or math.isnan(self.right.angle_deg):
            return "too steep"
        return "fitted"

    @property
    def angle_deg(self) -> float:
        if self.status != "fitted":
            return math.nan
        return 0.5 * (self.left.angle_deg + self.right.angle_deg)

    @property
    def angle_uncertainty_deg(self) -> float:
        if self.status != "fitted":
            return math.nan
        return 0.5 * math.hypot(self.left.angle_uncertainty_deg, self.right.angle_uncertainty_deg)

    @property
    def steeper_than_deg(self) -> float:
        """Where a flank was too short to fit: the smaller of the flanks' lower bounds; NaN otherwise."""
        if self.status != "too steep":
            return math.nan
        return min(f.steeper_than_deg if math.isnan(f.angle_deg) else f.angle_deg for f in (self.left, self.right))

    @property
    def flank_difference_deg(self) -> float:
        return self.left.angle_deg - self.right.angle_deg

    def to_dict(self) -> dict:
        return {"status": self.status, "angle_deg": self.angle_deg, "angle_uncertainty_deg": self.angle_uncertainty_deg,
                "angle_left_deg": self.left.angle_deg, "angle_left_uncertainty_deg": self.left.angle_uncertainty_deg,
                "angle_right_deg": self.right.angle_deg,
                "angle_right_uncertainty_deg": self.right.angle_uncertainty_deg,
                "flank_difference_deg": self.flank_difference_deg, "steeper_than_deg": self.steeper_than_deg,
                "heap_height_mm": self.heap_height_m * 1e3,
                "apex_x_mm": self.apex_x_m * 1e3, "min_height_mm": self.min_height_m * 1e3,
                "flank_range": list(self.flank_range),
                "bin_um": self.bin_width_m * 1e6, "left": self.left.to_dict(), "right": self.right.to_dict()}


def surface_profile(positions: np.ndarray, radii: np.ndarray, bin_width: float,
                    x_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres (K,) and heights h (K,) of the heap's free surface (m).

    ``positions`` (N, 3), ``radii`` (N,) in m, substrate at z = 0; bins of ``bin_width``
    cover ``x_range`` = (x0, x1).  h_k = max over particles of the top of the particle's
    disc within bin k: ``z + sqrt(R^2 - dx^2)`` with dx the distance from the centre to the
    nearest point of the bin (0 inside it); 0 where no disc reaches the bin.
    """
    if not (bin_width > 0 and math.isfinite(bin_width)):
        raise ValueError(f"bin_width = {bin_width!r} must be a positive length in m")
    x0, x1 = x_range
    n_bins = max(1, int(math.ceil((x1 - x0) / bin_width - 1e-9)))
    edges = x0 + bin_width * np.arange(n_bins + 1)
    h = np.zeros(n_bins)
    x, z = positions[:, 0], positions[:, 2]
    first = np.clip(np.floor((x - radii - x0) / bin_width).astype(np.int64), 0, n_bins - 1)
    last = np.clip(np.floor((x + radii - x0) / bin_width).astype(np.int64), 0, n_bins - 1)
    for k in range(int(np.max(last - first)) + 1 if len(x) else 0):
        bins = first + k
        use = bins <= last
        b = bins[use]
        dx = np.maximum(0.0, np.maximum(edges[b] - x[use], x[use] - edges[b + 1]))
        reach = dx < radii[use]
        top = z[use][reach] + np.sqrt(radii[use][reach] ** 2 - dx[reach] ** 2)
        np.maximum.at(h, b[reach], top)
    return 0.5 * (edges[:-1] + edges[1:]), h


def _flank_indices(h: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Indices of the run of bins that climbs from below ``lo`` to ``hi`` (scanning from index 0)."""
    above = np.nonzero(h >= hi)[0]
    if above.size == 0:
        return np.zeros(0, dtype=np.int64)
    top = int(above[0])
    below = np.nonzero(h[:top] < lo)[0]
    start = int(below[-1]) + 1 if below.size else 0
    return np.arange(start, top)


def _line_fit(side: str, x: np.ndarray, h: np.ndarray, min_points: int, rise: float, bin_width: float) -> FlankFit:
    n = len(x)
    if n < max(3, min_points):
        bound = math.degrees(math.atan(rise / ((n + 1) * bin_width))) if rise > 0 else math.nan
        return FlankFit(side, math.nan, math.nan, math.nan, math.nan, n,
                        (float(x[0]), float(x[-1])) if n else (math.nan, math.nan), math.nan, bound)
    xm = x.mean()
    sxx = float(np.sum((x - xm) ** 2))
    slope = float(np.sum((x - xm) * (h - h.mean())) / sxx)
    intercept = float(h.mean() - slope * xm)
    residual = h - (intercept + slope * x)
    sigma_slope = math.sqrt(float(np.sum(residual ** 2)) / (n - 2) / sxx)
    return FlankFit(side=side, slope=slope, intercept_m=intercept, angle_deg=math.degrees(math.atan(abs(slope))),
                    angle_uncertainty_deg=math.degrees(sigma_slope / (1.0 + slope * slope)), n_points=n,
                    x_range_m=(float(x[0]), float(x[-1])), residual_rms_m=float(np.sqrt(np.mean(residual ** 2))))


def flank_indices(h: np.ndarray, flank_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(left, right) indices of the bins each flank fit uses (see the module docstring)."""
    height = float(h.max()) if len(h) else 0.0
    lo, hi = flank_range[0] * height, flank_range[1] * height
    left = _flank_indices(h, lo, hi)
    right = len(h) - 1 - _flank_indices(h[::-1], lo, hi)[::-1]
    return left, right


def fit_flanks(x: np.ndarray, h: np.ndarray, flank_range: tuple[float, float] = (0.2, 0.8),
               min_points: int = 4, min_height: float = 0.0) -> ReposeFit:
    """Fit both flanks of the profile ``h`` (K,) at bin centres ``x`` (K,) (m); see the module docstring.

    ``flank_range``: (f_lo, f_hi), the fractions of the heap height fitted, 0 <= f_lo < f_hi <= 1;
    ``min_points``: a flank with fewer bins gets a NaN angle; ``min_height``: a profile lower
    than this (m) is no heap (status ``"no heap"``, e.g. 4 median diameters).
    """
    x = np.asarray(x, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    if x.shape != h.shape or x.ndim != 1:
        raise ValueError(f"x {x.shape} and h {h.shape} must be 1-D arrays of the same length")
    f_lo, f_hi = flank_range
    if not 0.0 <= f_lo < f_hi <= 1.0:
        raise ValueError(f"flank_range = {flank_range!r} must satisfy 0 <= low < high <= 1")
    left, right = flank_indices(h, flank_range)
    apex = int(np.argmax(h))
    bin_width = float(x[1] - x[0]) if len(x) > 1 else math.nan
    rise = (f_hi - f_lo) * float(h[apex])
    return ReposeFit(left=_line_fit("left", x[left], h[left], min_points, rise, bin_width),
                     right=_line_fit("right", x[right], h[right], min_points, rise, bin_width),
                     heap_height_m=float(h[apex]), apex_x_m=float(x[apex]), flank_range=(f_lo, f_hi),
                     bin_width_m=bin_width, min_height_m=float(min_height))


def plot_profile(path: Path, x: np.ndarray, h: np.ndarray, fit: ReposeFit, positions: np.ndarray | None = None,
                 radii: np.ndarray | None = None, title: str = "") -> Path:
    """PNG of the heap: particle discs (x-z, grey), the profile h(x) and the two fitted lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import EllipseCollection

    from powderbed.analysis.figures import _save
    from powderbed.atomic import write_bytes

    mm = 1e3
    fig, ax = plt.subplots(figsize=(8.0, 3.2))
    if positions is not None and radii is not None and len(radii):
        d = 2 * radii * mm
        ax.add_collection(EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=positions[:, [0, 2]] * mm,
                                            offset_transform=ax.transData, facecolors="0.8", edgecolors="none"))
    ax.step(x * mm, h * mm, where="mid", color="k", lw=0.8, label="surface h(x)")
    left, right = flank_indices(h, fit.flank_range)
    if fit.status == "no heap":
        left = right = np.zeros(0, dtype=np.int64)
    for flank, idx, colour in ((fit.left, left, "tab:blue"), (fit.right, right, "tab:red")):
        if idx.size:
            ax.plot(x[idx] * mm, h[idx] * mm, "o", ms=3, color=colour)
        if math.isfinite(flank.slope) and fit.status != "no heap":
            xs = np.array(flank.x_range_m)
            ax.plot(xs * mm, (flank.intercept_m + flank.slope * xs) * mm, "-", lw=2, color=colour,
                    label=f"{flank.side}: {flank.angle_deg:.1f} ± {flank.angle_uncertainty_deg:.1f}°")
    for f in fit.flank_range:
        ax.axhline(f * fit.heap_height_m * mm, color="0.5", lw=0.5, ls=":")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_aspect("equal")
    ax.set_xlim(x[0] * mm, x[-1] * mm)
    ax.set_ylim(0, max(fit.heap_height_m * 1.3, 0.12 * (x[-1] - x[0])) * mm)
    note = {"too steep": f"flank too steep to fit: angle > {fit.steeper_than_deg:.0f}°",
            "no heap": f"no heap: H = {fit.heap_height_m * mm:.3f} mm < {fit.min_height_m * mm:.3f} mm"}.get(fit.status)
    if note:
        ax.text(0.01, 0.95, note, transform=ax.transAxes, va="top", fontsize=8)
    ax.set_title(title or f"angle of repose {fit.angle_deg:.1f} ± {fit.angle_uncertainty_deg:.1f}° "
                          f"(flanks {fit.flank_range[0]:.0%}-{fit.flank_range[1]:.0%} of H)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path, write_bytes)
