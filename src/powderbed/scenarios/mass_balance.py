"""Where the powder of a spreading run is: the mass balance of every particle generated.

Each particle generated at the start is in exactly one category:

- ``layer``: in the domain, centre behind the blade's back face (x < x_front - thickness):
  what the blade has left on the substrate;
- ``under_blade``: in the domain, centre within the blade's footprint
  (x_front - thickness <= x <= x_front): passing through the gap;
- ``heap``: in the domain, centre in front of the blade's front face (x > x_front): the heap
  being pushed, and any powder that ran ahead of it;
- ``removed_x_min``: left the substrate behind x = 0 (through the gap under the resting blade);
- ``removed_x_max``: left past the substrate's end x = L;
- ``removed_z_min``: fell below the substrate;
- ``removed_other``: left through any other bound (y_min, y_max, z_max; none is set in the
  spreading scenario, so this stays 0 there, but it keeps the balance exhaustive).

"In the domain" means inside the removal bounds.  The engine removes particles that crossed a
bound only at its next neighbour-list build, so a particle beyond a bound but still in the
engine's arrays is counted as removed through that bound already, with the engine's rule: the
first bound crossed in the order x, y, z.  Counts are numbers of particles; volumes are solid
volumes 4/3 pi R^3 (m^3; the log and summary give mm^3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IN_DOMAIN = ("layer", "under_blade", "heap")
REMOVED = ("removed_x_min", "removed_x_max", "removed_z_min", "removed_other")
#: every category, each particle in exactly one
CATEGORIES = IN_DOMAIN + REMOVED
#: engine removal bound (``Simulation.removed_by_bound`` key) -> category
BOUND_CATEGORY = {"x_min": "removed_x_min", "x_max": "removed_x_max", "z_min": "removed_z_min",
                  "y_min": "removed_other", "y_max": "removed_other", "z_max": "removed_other"}
#: columns of log.csv: count and solid volume (mm^3) of each category
LOG_COLUMNS = tuple(f"{c}_{q}" for c in CATEGORIES for q in ("count", "volume_mm3"))

MM3 = 1e-9


@dataclass(frozen=True)
class MassBalance:
    """Counts and solid volumes (m^3) per category (``CATEGORIES``)."""

    counts: dict[str, int]
    volumes_m3: dict[str, float]

    @property
    def total_count(self) -> int:
        return int(sum(self.counts.values()))

    @property
    def total_volume_m3(self) -> float:
        return float(sum(self.volumes_m3.values()))

    def log_fields(self) -> dict[str, object]:
        """The log.csv columns (``LOG_COLUMNS``): counts and volumes in mm^3."""
        out: dict[str, object] = {}
        for c in CATEGORIES:
            out[f"{c}_count"] = self.counts[c]
            out[f"{c}_volume_mm3"] = repr(self.volumes_m3[c] / MM3)
        return out

    def to_dict(self) -> dict:
        """For summary.json: category -> {count, volume_mm3}, plus the totals."""
        out = {c: {"count": self.counts[c], "volume_mm3": self.volumes_m3[c] / MM3} for c in CATEGORIES}
        out["total"] = {"count": self.total_count, "volume_mm3": self.total_volume_m3 / MM3}
        return out


def mass_balance(positions: np.ndarray, radii: np.ndarray, blade_x_front: float, blade_thickness: float,
                 removal_lo, removal_hi, removed_by_bound: dict | None = None) -> MassBalance:
    """Classify the particles still held by the engine and add those it removed.

    Args:
        positions: (N, 3) centres (m) of the particles the engine holds.
        radii: (N,) radii (m).
        blade_x_front: x of the blade's front face (m); its back face is at x_front - thickness.
        blade_thickness: blade thickness (m), > 0.
        removal_lo, removal_hi: (3,) removal bounds (m), -inf / inf where unbounded.
        removed_by_bound: the engine's tally ``{"x_min": [count, volume m^3], ...}`` of the
            particles it already removed (``Simulation.removed_by_bound``); None: none removed.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    if positions.shape[0] != radii.shape[0]:
        raise ValueError(f"positions ({positions.shape[0]}) and radii ({radii.shape[0]}) differ in length")
    if not blade_thickness > 0:
        raise ValueError(f"blade_thickness = {blade_thickness!r} must be > 0 (m)")
    lo = np.asarray(removal_lo, dtype=np.float64).reshape(3)
    hi = np.asarray(removal_hi, dtype=np.float64).reshape(3)
    volume = 4.0 / 3.0 * np.pi * radii**3
    counts = dict.fromkeys(CATEGORIES, 0)
    volumes = dict.fromkeys(CATEGORIES, 0.0)

    def add(category: str, mask: np.ndarray) -> None:
        counts[category] += int(np.count_nonzero(mask))
        volumes[category] += float(volume[mask].sum())

    below, above = positions < lo, positions > hi
    outside = below | above
    inside = ~outside.any(axis=1)
    first = np.argmax(outside, axis=1)  # first bound crossed, in the order x, y, z
    for d, axis in enumerate("xyz"):
        for side, crossed in (("min", below[:, d]), ("max", above[:, d])):
            add(BOUND_CATEGORY[f"{axis}_{side}"], ~inside & (first == d) & crossed)
    x = positions[:, 0]
    back = blade_x_front - blade_thickness
    add("layer", inside & (x < back))
    add("under_blade", inside & (x >= back) & (x <= blade_x_front))
    add("heap", inside & (x > blade_x_front))
    for bound, (n, v) in (removed_by_bound or {}).items():
        category = BOUND_CATEGORY[bound]
        counts[category] += int(n)
        volumes[category] += float(v)
    return MassBalance(counts=counts, volumes_m3=volumes)
