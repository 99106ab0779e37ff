r"""Porosity and specific surface per column cell from DEM spheres (exact slab–sphere cuts).

A column of cross-section area :math:`A_c` is cut into horizontal slabs (cells) by the
increasing elevations ``z_edges``. The part of a sphere (centre elevation :math:`z_c`, radius
:math:`r`) below the plane :math:`z = t` is a spherical cap of height
:math:`h = r + \mathrm{clip}(t - z_c, -r, r)`,

.. math:: V_{cap}(h) = \frac{\pi h^2 (3 r - h)}{3},

and (Archimedes) the sphere surface between two planes is :math:`2\pi r` times the height of
the sphere inside the slab. Both are exact, so the solid volume and surface of a cell are exact
sums over the spheres that cut it. Laterally the spheres are taken to lie inside the column
(walls) or to be periodic images of each other (periodic laterals): only elevations matter.

Porosity :math:`n = 1 - V_s / (A_c \Delta z)`; specific surface (eq. 4.11 of the thesis)
:math:`S_s = S / (\rho_s V_s)`, surface over solid mass, m²/kg.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ColumnBins",
    "bin_spheres",
    "cell_index",
    "sphere_cap_volume_below",
    "sphere_slab_area",
    "sphere_slab_volume",
]


def sphere_cap_volume_below(t, zc, r) -> np.ndarray:
    """Volume of a sphere (centre elevation ``zc``, radius ``r``) below the plane ``z = t`` [m³].

    Broadcasts over all arguments.
    """
    r = np.asarray(r, dtype=float)
    h = r + np.clip(np.asarray(t, dtype=float) - zc, -r, r)
    return np.pi * h * h * (3.0 * r - h) / 3.0


def sphere_slab_volume(z_lo, z_hi, zc, r) -> np.ndarray:
    """Volume of a sphere inside the slab ``z_lo <= z <= z_hi`` [m³] (spherical-cap formula)."""
    return sphere_cap_volume_below(z_hi, zc, r) - sphere_cap_volume_below(z_lo, zc, r)


def sphere_slab_area(z_lo, z_hi, zc, r) -> np.ndarray:
    """Surface of a sphere inside the slab ``z_lo <= z <= z_hi`` [m²] (2πr × height inside)."""
    r = np.asarray(r, dtype=float)
    hi = np.clip(np.asarray(z_hi, dtype=float) - zc, -r, r)
    lo = np.clip(np.asarray(z_lo, dtype=float) - zc, -r, r)
    return 2.0 * np.pi * r * (hi - lo)


def cell_index(z_edges, z) -> np.ndarray:
    """Cell of each elevation: ``k`` with ``z_edges[k] <= z < z_edges[k+1]``.

    Returns -1 below the column and ``len(z_edges) - 1`` at or above its top (the top edge
    itself belongs to the last cell).
    """
    edges = np.asarray(z_edges, dtype=float)
    z = np.asarray(z, dtype=float)
    k = np.searchsorted(edges, z, side="right") - 1
    m = len(edges) - 1
    k = np.where(z == edges[-1], m - 1, k)
    return np.where(z > edges[-1], m, k)


@dataclass(frozen=True)
class ColumnBins:
    """Solid content of each column cell.

    Attributes
    ----------
    z_edges : ndarray, (M + 1,)
        Cell boundaries [m], increasing.
    cross_section : float
        Column cross-section area [m²].
    solid_volume : ndarray, (M,)
        Sphere volume inside each cell [m³].
    solid_surface : ndarray, (M,)
        Sphere surface inside each cell [m²].
    rho_s : float
        Solid density [kg/m³].
    """

    z_edges: np.ndarray
    cross_section: float
    solid_volume: np.ndarray
    solid_surface: np.ndarray
    rho_s: float

    @property
    def cell_volume(self) -> np.ndarray:
        """Volume of each cell [m³]."""
        return self.cross_section * np.diff(self.z_edges)

    @property
    def porosity(self) -> np.ndarray:
        """Porosity n of each cell."""
        return 1.0 - self.solid_volume / self.cell_volume

    @property
    def solid_fraction(self) -> np.ndarray:
        """Solid volume fraction 1 − n of each cell."""
        return self.solid_volume / self.cell_volume

    @property
    def specific_surface(self) -> np.ndarray:
        """Specific surface S_s = surface / solid mass [m²/kg] (eq. 4.11); NaN in empty cells."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(
                self.solid_volume > 0,
                self.solid_surface / (self.rho_s * self.solid_volume),
                np.nan,
            )

    @property
    def solid_mass(self) -> np.ndarray:
        """Solid mass in each cell [kg]."""
        return self.rho_s * self.solid_volume


def bin_spheres(z_edges, cross_section: float, z, r, rho_s: float) -> ColumnBins:
    """Exact solid volume and surface of spheres in each horizontal cell of a column.

    Parameters
    ----------
    z_edges : array_like, (M + 1,)
        Increasing cell boundaries [m].
    cross_section : float
        Column cross-section area [m²].
    z : array_like, (N,)
        Elevations of the sphere centres [m].
    r : array_like, (N,) or scalar
        Sphere radii [m].
    rho_s : float
        Solid density [kg/m³] (for the specific surface).

    Returns
    -------
    ColumnBins
        Per-cell solid volume and surface, porosity and specific surface. Parts of spheres
        outside the column are not counted.
    """
    edges = np.asarray(z_edges, dtype=float)
    if edges.ndim != 1 or len(edges) < 2 or np.any(~(np.diff(edges) > 0)):
        raise ValueError(
            f"z_edges must be a 1-D increasing array of at least two elevations [m], got {edges}"
        )
    if not cross_section > 0:
        raise ValueError(f"cross_section must be > 0 m², got {cross_section!r}")
    z = np.asarray(z, dtype=float).ravel()
    r = np.broadcast_to(np.asarray(r, dtype=float), z.shape)
    bad = ~(r >= 0) | ~np.isfinite(r)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"radii must be finite and >= 0 m: {int(bad.sum())} are not (first: row {i}, "
            f"{float(r[i])!r})"
        )
    m = len(edges) - 1
    vol = np.zeros(m)
    surf = np.zeros(m)
    if z.size:
        lo = np.clip(cell_index(edges, z - r), 0, m - 1)
        hi = np.clip(cell_index(edges, z + r), 0, m - 1)
        span = int(np.max(hi - lo)) if len(lo) else 0
        for j in range(span + 1):
            k = lo + j
            sel = k <= hi
            kk, zz, rr = k[sel], z[sel], r[sel]
            a, b = edges[kk], edges[kk + 1]
            vol += np.bincount(kk, weights=sphere_slab_volume(a, b, zz, rr), minlength=m)
            surf += np.bincount(kk, weights=sphere_slab_area(a, b, zz, rr), minlength=m)
    return ColumnBins(edges.copy(), float(cross_section), vol, surf, float(rho_s))
