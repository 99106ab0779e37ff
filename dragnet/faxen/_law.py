"""Faxén's law on the undisturbed skeleton flow: a drag estimate for the small sphere."""

from __future__ import annotations

import numpy as np

__all__ = ["faxen_drag"]


def faxen_drag(packing, d, centers, L: float = 0.01, field=None) -> np.ndarray:
    r"""Normalised Faxén drag of small spheres in the skeleton flow of ``packing``.

    .. math::

        \frac{F_y}{\Delta P L^2} = \frac{3 \pi \mu d \,(u_y + \tfrac{d^2}{24} \nabla^2 u_y)}
        {\Delta P L^2}
        = \frac{3 \pi d}{L^2} \Big(\hat u_y + \frac{d^2}{24} \widehat{\nabla^2 u}_y\Big)

    (Faxén's first law for a sphere in a Stokes flow; ``u`` is the skeleton flow without the
    small sphere, evaluated at its centre; Happel & Brenner, *Low Reynolds number
    hydrodynamics*, eq. 3-2.41). It neglects the walls' reflection of the sphere's
    disturbance, so it is the small-``d/D``, open-pore limit of the FEM drag; its error grows
    with ``d`` and near walls.

    Parameters
    ----------
    packing : str or array of str
        SC, BCC or FCC (one, or one per sphere).
    d : float or array
        Small-sphere diameters [m].
    centers : array, shape (N, 3) or (3,)
        Centres [m] in the unit cell ``[0, L]^3`` (flow along +y).
    L : float
        Cell side [m] of the centres; the shipped fields are for ``L = 0.01``, other sizes are
        scaled geometrically (Stokes flow in similar cells is similar).
    field : SkeletonField, optional
        Use this field instead of the shipped one (single packing only).

    Returns
    -------
    ndarray, shape (N,)
        ``F_y / (dP L^2)``.
    """
    from dragnet.unitcells import UnitCell
    from dragnet.unitcells._cell import _check_packing

    from ._field import load_field

    if not (np.isfinite(L) and L > 0):
        raise ValueError(f"L={L!r} must be a cell side > 0 m")
    c = np.atleast_2d(np.asarray(centers, dtype=float))
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"centers must have shape (N, 3) or (3,) in m, got {np.shape(centers)}")
    n = len(c)
    d = np.broadcast_to(np.asarray(d, dtype=float), (n,))
    if np.any(~np.isfinite(d)) or np.any(d <= 0):
        raise ValueError(f"d must be positive and finite, got {d[~(np.isfinite(d) & (d > 0))][:3]}")
    packs = np.broadcast_to(np.asarray(packing, dtype=object), (n,))
    out = np.empty(n)
    for p in np.unique(packs.astype(str)):
        sel = packs.astype(str) == p
        f = field if field is not None else load_field(p)
        if field is not None and f.packing != _check_packing(p):
            raise ValueError(
                f"the given field is of {f.packing}, not of the packing {str(p)!r} asked"
            )
        s = f.L / L  # geometric scaling to the field's cell
        ds = d[sel] * s
        # in the fluid, clear of every large sphere and face: else the law means nothing (a
        # centre in the solid interpolates to 0)
        ok = UnitCell.from_params(str(p), L=f.L).valid_mask(c[sel] * s, ds / 2)
        if not ok.all():
            i = int(np.flatnonzero(sel)[np.flatnonzero(~ok)[0]])
            raise ValueError(
                f"{int((~ok).sum())} sphere(s) not in the fluid of the {p} cell (they overlap or "
                f"touch a large sphere, or leave the cell); first: index {i}, centre "
                f"{c[i].tolist()} m, d = {float(d[i])!r} m"
            )
        u, lap = f.interpolate(c[sel] * s)
        out[sel] = 3 * np.pi * ds * (u[:, 1] + ds**2 / 24 * lap[:, 1]) / f.L**2
    return out
