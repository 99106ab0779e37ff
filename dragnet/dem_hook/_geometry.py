"""Exact volume and surface of a sphere inside an axis-aligned box, vectorised over pairs.

Closed form, no quadrature. For the unit ball and thresholds ``a, b, c >= 0`` let the *corner
piece* be ``K(a, b, c) = B ∩ {x > a, y > b, z > c}``. The box indicator along one axis is a
signed sum of one-sided indicators with thresholds >= 0 (the ball is symmetric in every
coordinate):

- ``lo < 0 < hi``:  ``1{lo<x<hi} = 2·1{x>0} − 1{x>hi} − 1{−x>−lo}``
- ``0 <= lo``:      ``1{lo<x<hi} = 1{x>lo} − 1{x>hi}``
- ``hi <= 0``:      ``1{lo<x<hi} = 1{−x>−hi} − 1{−x>−lo}``

(terms whose threshold is >= 1 vanish), so the volume or area of the sphere in the box is a
signed sum of at most 27 corner pieces, and a sphere cut by one face needs two. The corner
piece's surface follows from Archimedes' theorem (the area between heights z and z + dz of the
unit sphere is 2π dz): with ρ(z)² = 1 − z² the arc of the circle at height z in the quadrant
{x > a, y > b} has angle π/2 − asin(a/ρ) − asin(b/ρ), and

    ∫ asin(a/ρ(z)) dz = z·asin(a/ρ) + a·asin(z/√(1−a²)) − atan(a z / √(1−a²−z²)),

integrated from z = c to z_m = √(1 − a² − b²). Its volume is then given by the divergence
theorem, ``V = (S − a·F_a − b·F_b − c·F_c) / 3``, with S the spherical part of the boundary and
``F_a`` the area of the flat face on the plane x = a (a disc ∩ quadrant, also closed form). All
inverse sines are written as ``atan2`` with the square roots computed directly, which keeps full
precision up to the tangent cases.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["sphere_box_area", "sphere_box_volume", "sphere_box_volume_area"]

_HALF_PI = 0.5 * math.pi
_TINY = 1e-300
#: Pairs processed at once by the inclusion–exclusion (bounds the 27-term temporaries).
_CHUNK = 32768


def _corner_unit(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Volume and surface of the unit ball in ``{x > a, y > b, z > c}`` (the corner piece K).

    Requires ``a, b, c >= 0``, ``(a, b) != (0, 0)`` (then atan2(a, b) + atan2(b, a) = π/2) and
    ``a² + b² + c² < 1``; the result is symmetric in the three thresholds.
    """
    a2, b2, c2 = a * a, b * b, c * c
    zm = np.sqrt(np.maximum(1.0 - a2 - b2, 0.0))
    sac = np.sqrt(np.maximum(1.0 - a2 - c2, 0.0))
    sbc = np.sqrt(np.maximum(1.0 - b2 - c2, 0.0))
    t_zb = np.arctan2(zm, b)  # = π/2 − asin(b/√(1−a²)) on the face x = a
    t_za = np.arctan2(zm, a)
    t_a_ac = np.arctan2(a, sac)
    t_c_ac = np.arctan2(c, sac)
    t_b_bc = np.arctan2(b, sbc)
    t_c_bc = np.arctan2(c, sbc)
    # spherical surface S(a, b, c); zm·(atan2(a, b) + atan2(b, a)) = zm·π/2 cancels (a > 0)
    s = (
        -_HALF_PI * c
        - a * t_zb
        + np.arctan2(a * zm, b)
        - b * t_za
        + np.arctan2(b * zm, a)
        + c * t_a_ac
        + a * t_c_ac
        - np.arctan2(a * c, sac)
        + c * t_b_bc
        + b * t_c_bc
        - np.arctan2(b * c, sbc)
    )
    # flat faces: disc of radius² 1 − s² in the quadrant beyond the two other thresholds
    fa = 0.5 * (1.0 - a2) * (t_zb - t_c_ac) - 0.5 * (b * zm + c * sac) + b * c
    fb = 0.5 * (1.0 - b2) * (t_za - t_c_bc) - 0.5 * (a * zm + c * sbc) + a * c
    fc = 0.5 * (1.0 - c2) * (_HALF_PI - t_a_ac - t_b_bc) - 0.5 * (a * sac + b * sbc) + a * b
    vol = (s - a * fa - b * fb - c * fc) / 3.0
    return vol, s


def _edge_unit(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_corner_unit` for ``c = 0`` (two planes), with 4 instead of 10 arctangents.

    Requires ``(a, b) != (0, 0)``; gives 0 when ``a² + b² >= 1``.
    """
    zm = np.sqrt(np.maximum(1.0 - a * a - b * b, 0.0))
    t_zb = np.arctan2(zm, b)
    t_za = np.arctan2(zm, a)
    s = -a * t_zb + np.arctan2(a * zm, b) - b * t_za + np.arctan2(b * zm, a)
    fa = 0.5 * (1.0 - a * a) * t_zb - 0.5 * b * zm
    fb = 0.5 * (1.0 - b * b) * t_za - 0.5 * a * zm
    return (s - a * fa - b * fb) / 3.0, s


def _corner_terms(t0, t1, t2) -> tuple[np.ndarray, np.ndarray]:
    """Volume and area of the unit ball beyond thresholds ``t0, t1, t2`` (each in [0, 1))."""
    a = np.maximum(np.maximum(t0, t1), t2)  # sort descending: a >= b >= c
    c = np.minimum(np.minimum(t0, t1), t2)
    b = (t0 + t1 + t2) - a - c
    vol = np.zeros(len(a))
    area = np.zeros(len(a))
    inside = a * a + b * b + c * c < 1.0  # else the piece is empty
    n0 = a <= 0.0
    vol[n0] = math.pi / 6.0
    area[n0] = _HALF_PI
    one = inside & ~n0 & (b <= 0.0)  # a single plane: a quarter of a cap
    x = a[one]
    vol[one] = math.pi / 12.0 * (1.0 - x) ** 2 * (2.0 + x)
    area[one] = _HALF_PI * (1.0 - x)
    two = inside & (b > 0.0) & (c <= 0.0)
    if np.any(two):
        vol[two], area[two] = _edge_unit(a[two], b[two])
    three = inside & (c > 0.0)
    if np.any(three):
        vol[three], area[three] = _corner_unit(a[three], b[three], c[three])
    return vol, area


def _cut_unit(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Volume and area of the unit ball (centre 0) inside boxes ``[lo, hi]`` (P, 3)."""
    n = len(lo)
    straddle = (lo < 0.0) & (hi > 0.0)
    neg = (hi <= 0.0) & ~straddle
    # up to three one-sided terms per axis (threshold t >= 0, coefficient); the first always
    # exists, the others only when their plane cuts the ball (t < 1)
    t0 = np.where(straddle, 0.0, np.where(neg, -hi, lo))
    c0 = np.where(straddle, 2.0, 1.0)
    t1 = np.where(neg, -lo, hi)
    v1 = t1 < 1.0
    t2 = -lo
    v2 = straddle & (t2 < 1.0)
    t1 = np.where(v1, t1, t2)  # compact: a valid third term moves to the second slot
    v1, v2 = v1 | v2, v1 & v2
    nk = 1 + v1.astype(np.intp) + v2  # terms per axis, (P, 3)
    n12 = nk[:, 1] * nk[:, 2]
    counts = nk[:, 0] * n12
    p = np.repeat(np.arange(n), counts)
    loc = np.arange(len(p)) - np.repeat(np.cumsum(counts) - counts, counts)
    n12p = n12[p]
    i = loc // n12p
    rem = loc - i * n12p
    n2p = nk[p, 2]
    j = rem // n2p
    k = rem - j * n2p
    T = np.stack([t0, t1, t2], axis=2).reshape(n, 9)  # slot s of axis x at 3 x + s
    C = np.stack([c0, np.full_like(c0, -1.0), np.full_like(c0, -1.0)], axis=2).reshape(n, 9)
    ta, tb, tc = T[p, i], T[p, 3 + j], T[p, 6 + k]
    w = C[p, i] * C[p, 3 + j] * C[p, 6 + k]
    cv, ca = _corner_terms(ta, tb, tc)
    return np.bincount(p, w * cv, n), np.bincount(p, w * ca, n)


def _cut_centred_unit(ax, ay, az, hh) -> tuple[np.ndarray, np.ndarray]:
    """Unit ball in the cube ``[-hh, hh]³`` for ball centres at ``(±ax, ±ay, ±az)``, hh >= 1.

    The fast path of :func:`_cut_unit` for boxes at least as wide as the ball, which can then
    reach at most one face per axis. With ``t = hh − |u|`` the signed distance from the centre
    to the nearest face (reflected to +t), an axis is *uncut* (U, ``t >= 1``), *cut* (C,
    ``0 <= t < 1``: indicator ``2·1{x>0} − 1{x>t}``) or *outside* (O, ``t < 0``: indicator
    ``1{x>−t}``). Expanding the product, the ball in the box is

        Σ_T (−1)^(|T| − n_O) 2^(3 − |T|) K(|t_T|)  over the axis sets T ⊇ O with no U axis,

    K the corner piece beyond the thresholds |t_k|, k ∈ T (:func:`_corner_unit`; one threshold:
    a quarter cap, two: :func:`_edge_unit`). The size of T fixes the kind of piece, so every
    term is evaluated on whole arrays. Arguments are 1-D arrays of equal length, ``ax, ay,
    az >= 0``.
    """
    t = (hh - ax, hh - ay, hh - az)
    out = [tk < 0.0 for tk in t]
    unc = [tk >= 1.0 for tk in t]
    # thresholds |t| in (0, 1]: zero is nudged to a denormal so that K's formulas (which need a
    # non-zero first argument) hold; > 1 is clamped (the piece is empty)
    th = [np.minimum(np.maximum(np.abs(tk), _TINY), 1.0) for tk in t]
    n_out = out[0].astype(np.int8) + out[1] + out[2]
    odd = (n_out & 1).astype(bool)
    none_out = n_out == 0
    full = none_out.astype(np.float64)
    vol = full * (4.0 / 3.0 * math.pi)  # T = ∅: 8 K(∅) = the ball
    area = full * (4.0 * math.pi)
    for k in range(3):  # |T| = 1: quarter caps, coefficient −4 (no O axis) or +4 (T = O)
        valid = ~unc[k] & (none_out | ((n_out == 1) & out[k]))
        w = np.where(valid, np.where(none_out, -4.0, 4.0), 0.0)
        x = th[k]
        vol += w * (math.pi / 12.0) * (1.0 - x) ** 2 * (2.0 + x)
        area += w * _HALF_PI * (1.0 - x)
    for k, m in ((0, 1), (0, 2), (1, 2)):  # |T| = 2: edges, coefficient ∓2
        rest = 3 - k - m
        valid = ~unc[k] & ~unc[m] & ~out[rest]
        sel = np.flatnonzero(valid)
        if len(sel):
            v, a = _edge_unit(th[k][sel], th[m][sel])
            w = np.where(odd[sel], -2.0, 2.0)
            vol[sel] += w * v
            area[sel] += w * a
    sel = np.flatnonzero(~unc[0] & ~unc[1] & ~unc[2])  # |T| = 3: corners, coefficient ±1
    if len(sel):
        a0, a1, a2 = th[0][sel], th[1][sel], th[2][sel]
        v, a = _corner_unit(a0, a1, a2)
        w = np.where(odd[sel], 1.0, -1.0) * (a0 * a0 + a1 * a1 + a2 * a2 < 1.0)
        vol[sel] += w * v
        area[sel] += w * a
    return vol, area


def _prepare(centers, radii, lower, upper):
    c = np.asarray(centers, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    for name, arr in (("centers", c), ("lower", lo), ("upper", hi)):
        if arr.ndim == 0 or arr.shape[-1] != 3:
            raise ValueError(f"{name} must have shape (..., 3) in m, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            bad = float(arr[~np.isfinite(arr)].ravel()[0])
            raise ValueError(f"{name} must be finite (m), got {bad!r}")
    if not np.all(np.isfinite(r)) or np.any(r <= 0):
        bad = r[~(np.isfinite(r) & (r > 0))].ravel()[0]
        raise ValueError(f"radii must be finite and > 0 m, got {float(bad)!r}")
    if np.any(hi < lo):
        lo_b, hi_b = np.broadcast_arrays(lo, hi)
        i = np.unravel_index(int(np.argmax(hi_b < lo_b)), hi_b.shape)
        raise ValueError(
            f"upper must be >= lower on every axis (box corners in m); box {i[:-1]}: axis "
            f"{i[-1]} has lower {float(lo_b[i])!r} > upper {float(hi_b[i])!r}"
        )
    shape = np.broadcast_shapes(c.shape[:-1], r.shape, lo.shape[:-1], hi.shape[:-1])
    c = np.broadcast_to(c, shape + (3,)).reshape(-1, 3)
    r = np.broadcast_to(r, shape).reshape(-1)
    lo = np.broadcast_to(lo, shape + (3,)).reshape(-1, 3)
    hi = np.broadcast_to(hi, shape + (3,)).reshape(-1, 3)
    return shape, c, r, lo, hi


def _volume_area(c, r, lo, hi):
    """Unvalidated core on flat arrays: ``(P, 3)`` centres, ``(P,)`` radii, box corners."""
    n = len(r)
    inv = 1.0 / r
    ulo = (lo - c) * inv[:, None]
    uhi = (hi - c) * inv[:, None]
    outside = np.any(ulo >= 1.0, axis=1) | np.any(uhi <= -1.0, axis=1)
    inside = np.all(ulo <= -1.0, axis=1) & np.all(uhi >= 1.0, axis=1)
    vol = np.zeros(n)
    area = np.zeros(n)
    vol[inside] = 4.0 / 3.0 * math.pi * r[inside] ** 3
    area[inside] = 4.0 * math.pi * r[inside] ** 2
    # the box wholly inside the sphere (its farthest corner within r): the box itself, no
    # surface (the general formula gives it only to round-off, ±1e-20 r²)
    within = np.sum(np.maximum(ulo * ulo, uhi * uhi), axis=1) <= 1.0
    vol[within] = np.prod(hi[within] - lo[within], axis=1)
    cut = np.flatnonzero(~(outside | inside | within))
    for s in range(0, len(cut), _CHUNK):
        idx = cut[s : s + _CHUNK]
        v, a = _cut_unit(ulo[idx], uhi[idx])
        rr = r[idx]
        vol[idx] = v * rr**3
        area[idx] = a * rr**2
    return vol, area


def sphere_box_volume_area(centers, radii, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Volume of each sphere inside a box and the area of its surface inside the box.

    Exact closed form (see the module docstring), vectorised over many (sphere, box) pairs;
    the arguments broadcast against each other.

    Parameters
    ----------
    centers : array_like, shape (..., 3)
        Sphere centres [m].
    radii : array_like, shape (...)
        Sphere radii [m], > 0.
    lower, upper : array_like, shape (..., 3)
        Opposite corners of the axis-aligned boxes [m], ``upper >= lower``.

    Returns
    -------
    volume : numpy.ndarray
        Volume of the sphere inside the box [m³], broadcast shape.
    area : numpy.ndarray
        Area of the sphere's surface inside the box [m²].
    """
    shape, c, r, lo, hi = _prepare(centers, radii, lower, upper)
    vol, area = _volume_area(c, r, lo, hi)
    return vol.reshape(shape), area.reshape(shape)


def sphere_box_volume(centers, radii, lower, upper) -> np.ndarray:
    """Volume of each sphere inside an axis-aligned box [m³]; see :func:`sphere_box_volume_area`."""
    return sphere_box_volume_area(centers, radii, lower, upper)[0]


def sphere_box_area(centers, radii, lower, upper) -> np.ndarray:
    """Area of each sphere's surface inside a box [m²]; see :func:`sphere_box_volume_area`."""
    return sphere_box_volume_area(centers, radii, lower, upper)[1]
