"""The in-memory particle configuration every reader returns and every writer takes.

Units are SI (m, m/s, rad/s, s). This is the one conversion point between file
formats, the engine and the analysis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Box:
    """Axis-aligned simulation box.

    Attributes:
        lo, hi: (3,) lower and upper corners (m).
        periodic: (3,) bool, periodicity along x, y, z.
    """

    lo: np.ndarray
    hi: np.ndarray
    periodic: np.ndarray = field(default_factory=lambda: np.array([False, True, False]))

    def __post_init__(self) -> None:
        self.lo = np.asarray(self.lo, dtype=np.float64).reshape(3)
        self.hi = np.asarray(self.hi, dtype=np.float64).reshape(3)
        self.periodic = np.asarray(self.periodic, dtype=bool).reshape(3)
        if not (np.all(np.isfinite(self.lo)) and np.all(np.isfinite(self.hi))):
            raise ValueError(f"box bounds must be finite, got lo={self.lo}, hi={self.hi}")
        if np.any(self.hi <= self.lo):
            raise ValueError(f"box hi must exceed lo on every axis, got lo={self.lo}, hi={self.hi}")

    @property
    def lengths(self) -> np.ndarray:
        """(3,) edge lengths (m)."""
        return self.hi - self.lo


@dataclass
class ParticleFrame:
    """One configuration of spheres.

    Attributes:
        positions: (N, 3) centres (m).
        radii: (N,) radii (m).
        box: the simulation box.
        ids: (N,) int64 particle ids (default 0..N-1).
        velocities: (N, 3) (m/s) or None.
        angular_velocities: (N, 3) (rad/s) or None.
        time: simulated time (s).
        metadata: free-form provenance (parameters, seed, version, source file).
    """

    positions: np.ndarray
    radii: np.ndarray
    box: Box
    ids: np.ndarray | None = None
    velocities: np.ndarray | None = None
    angular_velocities: np.ndarray | None = None
    time: float = 0.0
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.radii = np.ascontiguousarray(self.radii, dtype=np.float64)
        n = self.radii.shape[0]
        if self.positions.shape != (n, 3):
            raise ValueError(f"positions must have shape (N, 3) with N = {n} radii, got {self.positions.shape}")
        if self.ids is None:
            self.ids = np.arange(n, dtype=np.int64)
        self.ids = np.ascontiguousarray(self.ids, dtype=np.int64)
        if self.ids.shape != (n,):
            raise ValueError(f"ids must have shape ({n},), got {self.ids.shape}")
        for name in ("velocities", "angular_velocities"):
            value = getattr(self, name)
            if value is not None:
                value = np.ascontiguousarray(value, dtype=np.float64)
                if value.shape != (n, 3):
                    raise ValueError(f"{name} must have shape ({n}, 3), got {value.shape}")
                setattr(self, name, value)

    def __len__(self) -> int:
        return int(self.radii.shape[0])

    def validate(self, within_box: bool = True) -> None:
        """Raise ValueError naming the first problem: NaN coordinates, non-positive radii, an id
        used twice or, with ``within_box``, a centre outside the box along a non-periodic axis."""
        bad = ~np.all(np.isfinite(self.positions), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"particle id {self.ids[i]} has a non-finite position {self.positions[i]}")
        bad = ~(np.isfinite(self.radii) & (self.radii > 0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"particle id {self.ids[i]} has an invalid radius {self.radii[i]} (must be > 0)")
        order = np.argsort(self.ids, kind="stable")
        repeated = np.flatnonzero(self.ids[order][1:] == self.ids[order][:-1])
        if repeated.size:
            raise ValueError(f"particle id {self.ids[order][repeated[0]]} appears {int(np.sum(self.ids == self.ids[order][repeated[0]]))} "
                             "times (ids must be unique)")
        if within_box:
            for axis in np.flatnonzero(~self.box.periodic):
                tol = 1e-9 * self.box.lengths[axis]
                coordinate = self.positions[:, axis]
                outside = (coordinate < self.box.lo[axis] - tol) | (coordinate > self.box.hi[axis] + tol)
                if outside.any():
                    i = int(np.flatnonzero(outside)[0])
                    name = "xyz"[axis]
                    raise ValueError(
                        f"{int(outside.sum())} particle centre(s) lie outside the box along {name} "
                        f"[{self.box.lo[axis]:.6g}, {self.box.hi[axis]:.6g}] m (not periodic), e.g. id {self.ids[i]} at "
                        f"{name} = {coordinate[i]:.6g} m; give the right box (or units) for this configuration")
