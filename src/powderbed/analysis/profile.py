"""Profiles of a layer along the spreading direction x, and how much of a window the layer covers.

A profile cuts the substrate into bins along x (full width in y) and gives, per bin:

- ``z_mean``: the mean free-surface height z_s over the bin's grid points (bare substrate = 0);
- ``z95``: the 95th percentile of z_s over those points (the top of the layer, insensitive to a
  single tall particle);
- ``coverage``: the share of the bin's grid points where a particle covers the substrate
  (1 - exposed fraction);
- ``phi_mean``, ``phi_gap``: the packing fraction (SPEC 4.1) of the bin's box up to its own mean
  surface height, and up to the tool gap H (NaN for a bare bin with h_ref = mean);
- ``n_particles``: centres in the bin.

:func:`filled_fraction` is the window-filling diagnostic: the share of a region's length whose
bins hold a layer at all (coverage at least ``min_coverage``), so that statistics of a window
that is half bare substrate can be flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from powderbed.analysis.density import solid_volume_in_box
from powderbed.analysis.surface import HeightMap, height_map

#: a window_fill below this is flagged: the window statistics then mix layer and bare substrate
WINDOW_FILL_WARNING = 0.95
#: the percentile of z_s that ``z95`` reports
TOP_PERCENTILE = 95.0
#: fields of a profile, each (nb,), in the units of their names (m, or dimensionless)
PROFILE_FIELDS = ("x0_m", "x1_m", "z_mean_m", "z95_m", "coverage", "phi_mean", "phi_gap", "n_particles")


@dataclass(frozen=True)
class XProfile:
    """A layer's profile along x: (nb,) arrays per bin, lengths in m (see the module docstring)."""

    x0_m: np.ndarray
    x1_m: np.ndarray
    z_mean_m: np.ndarray
    z95_m: np.ndarray
    coverage: np.ndarray
    phi_mean: np.ndarray
    phi_gap: np.ndarray
    n_particles: np.ndarray

    @property
    def x_mid_m(self) -> np.ndarray:
        return 0.5 * (self.x0_m + self.x1_m)

    def as_arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in PROFILE_FIELDS}


def bin_edges(x_range: tuple[float, float], bin_length: float) -> np.ndarray:
    """Edges of consecutive bins of ``bin_length`` over ``x_range`` (m), the last one cut at the end."""
    x_from, x_to = x_range
    if not (bin_length > 0 and x_to > x_from):
        raise ValueError(f"need bin_length > 0 and x_range increasing, got {bin_length}, {x_range}")
    n = max(int(math.ceil((x_to - x_from) / bin_length - 1e-9)), 1)
    return np.array([x_from + k * bin_length for k in range(n)] + [x_to])


def profile_from_heights(heights: HeightMap, positions: np.ndarray, radii: np.ndarray, edges: np.ndarray,
                         gap: float, substrate_z: float = 0.0) -> XProfile:
    """The profile over the bins ``edges`` (m) of a height map computed from ``positions``, ``radii``.

    The boxes span the height map's y range, taken as the period in y; ``gap`` is the tool gap H (m).
    """
    y_lo, period = heights.y0, heights.dy * heights.z.shape[1]
    nb = len(edges) - 1
    out = {name: np.full(nb, np.nan) for name in PROFILE_FIELDS}
    out["x0_m"], out["x1_m"] = edges[:-1].copy(), edges[1:].copy()
    x = positions[:, 0]
    for k in range(nb):
        a, b = edges[k], edges[k + 1]
        out["n_particles"][k] = np.count_nonzero((x >= a) & (x < b) if k < nb - 1 else (x >= a) & (x <= b))
        z = heights.z[heights.columns(a, b)]
        if z.size == 0:
            continue
        z_mean = float(z.mean())
        out["z_mean_m"][k] = z_mean
        out["z95_m"][k] = float(np.percentile(z, TOP_PERCENTILE))
        out["coverage"][k] = float(np.count_nonzero(z > 0.0)) / z.size
        for key, h in (("phi_mean", z_mean), ("phi_gap", gap)):
            if h > 0:
                v = solid_volume_in_box(positions, radii, (a, y_lo, substrate_z), (b, y_lo + period, substrate_z + h),
                                        period_y=period)
                out[key][k] = v / ((b - a) * period * h)
    out["n_particles"] = out["n_particles"].astype(np.int64)
    return XProfile(**out)


def x_profile(positions: np.ndarray, radii: np.ndarray, x_range: tuple[float, float], y_range: tuple[float, float],
              bin_length: float, spacing: float, gap: float, substrate_z: float = 0.0) -> XProfile:
    """The profile along x of a layer periodic in y.

    Args:
        positions: (N, 3) centres (m); radii: (N,) radii (m).
        x_range: (x0, x1) the profiled length (m), e.g. the whole substrate [0, L].
        y_range: (y0, y1) one period in y (m).
        bin_length: bin length along x (m); the last bin is cut at x1.
        spacing: height-map grid spacing (m).
        gap: tool gap H (m), the box height of ``phi_gap``.
        substrate_z: substrate height (m).
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3).copy()
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    period = y_range[1] - y_range[0]
    positions[:, 1] = y_range[0] + np.mod(positions[:, 1] - y_range[0], period)
    heights = height_map(positions, radii, x_range, y_range, spacing, substrate_z=substrate_z)
    return profile_from_heights(heights, positions, radii, bin_edges(x_range, bin_length), gap, substrate_z)


def filled_fraction(z: np.ndarray, dx: float, bin_length: float, min_coverage: float) -> float:
    """Share of a region's length that holds a layer: bins of ``bin_length`` along x whose covered
    share of grid points (z > 0) is at least ``min_coverage``, weighted by their number of columns.

    Args:
        z: (nx, ny) free-surface heights of the region (m), x along the first axis.
        dx: grid spacing along x (m).
        bin_length: bin length (m); at least one grid column per bin.
        min_coverage: covered share (0-1) from which a bin counts as filled.
    """
    nx = z.shape[0]
    if nx == 0:
        return float("nan")
    per_bin = max(int(round(bin_length / dx)), 1)
    covered = np.count_nonzero(z > 0.0, axis=1).astype(np.float64)
    filled = 0
    for i0 in range(0, nx, per_bin):
        block = covered[i0:i0 + per_bin]
        if block.sum() / (block.size * z.shape[1]) >= min_coverage:
            filled += block.size
    return filled / nx
