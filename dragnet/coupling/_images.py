"""Image spheres across the lateral boundaries of a DEM box, for box-based drag inputs.

:func:`dragnet.dem_hook.predict_drag` measures porosity and the CGM shares in a box around each
small sphere and uses the positions as given. Near a lateral boundary that box reaches outside
the assembly; images fill it:

- :class:`MirrorImages`: reflections across walls. A wall is then a symmetry plane, which is
  exactly the lateral condition of the study's unit cells (an SC skeleton touching the walls
  continues as the same lattice);
- :class:`PeriodicImages`: shifted copies across periodic boundaries.

Only spheres within ``margin`` of a boundary are imaged (use half the box side plus the largest
radius). Corners get images of images.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MirrorImages", "PeriodicImages"]


class _Images:
    def __init__(self, lo, hi, axes=(0, 1), margin: float = np.inf):
        self.axes = tuple(int(a) for a in axes)
        self.lo = np.broadcast_to(np.asarray(lo, dtype=float), (len(self.axes),)).copy()
        self.hi = np.broadcast_to(np.asarray(hi, dtype=float), (len(self.axes),)).copy()
        if np.any(self.hi <= self.lo):
            raise ValueError("each upper bound must exceed the lower one")
        self.margin = float(margin)

    def _map(self, x, k, lower: bool):  # pragma: no cover - overridden
        raise NotImplementedError

    def __call__(self, positions, radii):
        """Images ``(positions (M, 3), radii (M,), source rows (M,))`` of the given spheres."""
        pos = np.asarray(positions, dtype=float)
        rad = np.asarray(radii, dtype=float)
        allp, allr, src = pos, rad, np.arange(len(pos))
        n0 = len(pos)
        for k, a in enumerate(self.axes):
            x = allp[:, a]
            new_p, new_r, new_s = [], [], []
            for lower in (True, False):
                near = (x - self.lo[k] < self.margin) if lower else (self.hi[k] - x < self.margin)
                p = allp[near].copy()
                p[:, a] = self._map(p[:, a], k, lower)
                new_p.append(p)
                new_r.append(allr[near])
                new_s.append(src[near])
            allp = np.vstack([allp, *new_p])
            allr = np.concatenate([allr, *new_r])
            src = np.concatenate([src, *new_s])
        return allp[n0:], allr[n0:], src[n0:]


class MirrorImages(_Images):
    """Reflections across the walls ``x_a = lo`` and ``x_a = hi`` of each axis in ``axes``.

    Parameters
    ----------
    lo, hi : float or array_like
        Wall positions [m] for each axis of ``axes``.
    axes : tuple of int
        Axes with walls (default the laterals x and y).
    margin : float
        Image the spheres whose centre lies within this distance of a wall [m].
    """

    def _map(self, x, k, lower):
        return 2.0 * (self.lo[k] if lower else self.hi[k]) - x


class PeriodicImages(_Images):
    """Copies shifted by the period ``hi − lo`` across periodic boundaries (same parameters)."""

    def _map(self, x, k, lower):
        period = self.hi[k] - self.lo[k]
        return x + period if lower else x - period
