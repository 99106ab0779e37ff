"""Bounding-volume descriptors of particles in a DEM assembly: the network's inputs.

Section 5.5 of the study: a box centred on each small particle gives the local porosity, the
specific surface and the nearest large particle, hence the CGM-V and CGM-S shares that, with the
size ratio and the offsets, feed the network. This module computes them exactly (closed-form
sphere ∩ box measures of :mod:`._geometry`), vectorised over all boxes at once.

Conventions
-----------
Flow frame
    Each box is axis-aligned in the *flow frame* of its particle: the rotation ``R`` taking the
    flow direction ``u`` (that of −∇p) onto +y, the unit cell's flow axis, by the smallest angle
    (Rodrigues; identity when the flow is along +y, the half-turn about z when it is along −y).
    For a flow along a coordinate axis the box is therefore axis-aligned in the DEM frame too.
    Offsets are rotated into that frame, so they compare with a unit cell's ``dx, dy, dz``.
Box size
    ``box_size`` is a side in metres (scalar, or one per particle), or a packing name:
    the side is then ``BOX_FACTORS[packing] × D``, with D the diameter of the nearest large
    particle (the box's own particle's diameter for large particles), which is the unit-cell
    side of that Table 5.1 packing: SC ``L = 2 D``, BCC ``L = 2 D / √3``, FCC ``L = √2 D``.
    The default (``None``) is ``"SC"``: a box of two large diameters.
Nearest large particle
    The large particle with the smallest surface gap ``|x − x_j| − R_j`` (for equal large radii,
    the nearest centre, as in :meth:`dragnet.unitcells.UnitCell.nearest_large`). Ties within
    1e-10 of the largest large diameter go to the lowest particle index (``UnitCell`` takes the
    first sphere of its lattice list, so an assembly listed in that order gives its choice).
Measures
    Everything inside the box counts by the part inside: porosity ``1 − ΣV / L³``, CGM-V share
    ``V_i / ΣV``, CGM-S share ``A_i / ΣA``, specific surface ``ΣA / ΣV`` (per unit solid volume;
    divide by the solid density for the study's S_s in m²/kg), skeleton porosity from the large
    particles only. Offsets ``dx, dy, dz`` are rescaled to the model's cell side:
    ``offset × length_scale / L``.

Neighbours
    Large and small particles are searched separately, each with its own largest radius as the
    margin. With one flow frame for all boxes (one pressure-gradient direction), candidates come
    from a grid of (x, y) columns sorted by z in the flow frame (:class:`_ColumnGrid`, all
    numpy); with per-particle frames, from ``cKDTree.query_ball_point`` in the Euclidean ball
    of radius half-diagonal + largest radius. Candidates are then filtered exactly. The nearest
    large particle comes from ``cKDTree.query`` on the large particles.
Compiled kernel
    With one flow frame, the box sums and the nearest large particle are computed by a small C
    kernel (``_kernel.c`` through ctypes, :mod:`._ckernel`; built on first use): cell grids
    per group, prefix sums for the cells wholly inside a box, the same closed forms (corner
    and edge pieces by Gauss–Bonnet, with fewer arctangents), and each cut pair of equal
    spheres in equal boxes computed once for both; the cut spheres' pieces are evaluated in
    batches by vectorised loops (same values on every CPU). It agrees with the numpy path to
    ~1e-12 (summation order differs). :func:`_boxes_pair` gets the boxes of the small and the
    large particles from one pass. ``DRAGNET_KERNEL=numpy`` forces the numpy path; without a C
    compiler it is used after one warning. The kernel runs on ``threads`` POSIX threads
    (default ``DRAGNET_THREADS``, else the usable cores, at most 8; fewer for small calls);
    the result does not depend on scheduling, and different counts agree to round-off.

Positions are used as given: no periodic images are added (a periodic DEM cell must pass the
images of the particles near its boundary).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ._geometry import _cut_centred_unit, _cut_unit, _volume_area

__all__ = [
    "BOX_FACTORS",
    "FEATURE_NAMES",
    "BoundingVolumes",
    "bounding_volumes",
    "box_sides",
    "flow_frame",
    "small_mask",
]

#: Box side / large-sphere diameter of the Table 5.1 unit cells (SPEC §1).
BOX_FACTORS = {"SC": 2.0, "BCC": 2.0 / math.sqrt(3.0), "FCC": math.sqrt(2.0)}
#: The study's 7 network inputs, in the order of :meth:`dragnet.unitcells.UnitCell.features`.
FEATURE_NAMES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "dx", "dy", "dz")
#: Default cell side [m] of the offsets (the Table 5.1 cells).
DEFAULT_LENGTH_SCALE = 0.01
#: Queries per neighbour-search chunk (bounds the pair arrays' memory).
_QUERY_CHUNK = 4096
#: Cut pairs per closed-form evaluation (keeps the temporaries in cache).
_GEOM_CHUNK = 32768
_TIE_RTOL = 1e-10


@dataclass(frozen=True, eq=False)
class BoundingVolumes:
    """Descriptors of the boxes centred on some particles of an assembly (one row per box).

    Attributes
    ----------
    index : numpy.ndarray of int, shape (M,)
        Particle centred in each box.
    box_size : numpy.ndarray, shape (M,)
        Box side L [m].
    solid_volume, solid_area : numpy.ndarray, shape (M,)
        Volume [m³] and surface [m²] of all particles inside the box.
    skeleton_volume : numpy.ndarray, shape (M,)
        Volume [m³] of the large particles inside the box.
    own_volume, own_area : numpy.ndarray, shape (M,)
        Volume and surface of the centred particle inside its box.
    nearest : numpy.ndarray of int, shape (M,)
        Nearest large particle, -1 if there is none (or if it was not asked for).
    offset : numpy.ndarray, shape (M, 3)
        Centre of the particle minus centre of the nearest large one, in the flow frame [m]
        (NaN without a nearest large particle).
    d_over_D : numpy.ndarray, shape (M,)
        Diameter ratio to the nearest large particle (NaN without one).
    rotation : numpy.ndarray, shape (M, 3, 3)
        Rotation from the DEM frame to each box's flow frame.
    length_scale : float
        Cell side [m] the scaled offsets ``dx, dy, dz`` refer to.
    """

    index: np.ndarray
    box_size: np.ndarray
    solid_volume: np.ndarray
    solid_area: np.ndarray
    skeleton_volume: np.ndarray
    own_volume: np.ndarray
    own_area: np.ndarray
    nearest: np.ndarray
    offset: np.ndarray
    d_over_D: np.ndarray
    rotation: np.ndarray
    length_scale: float = DEFAULT_LENGTH_SCALE

    def __len__(self) -> int:
        return len(self.index)

    @property
    def porosity(self) -> np.ndarray:
        """Porosity of the box, all particles counted: ``1 − ΣV / L³``."""
        return 1.0 - self.solid_volume / self.box_size**3

    @property
    def porosity_skeleton(self) -> np.ndarray:
        """Porosity of the box counting only the large particles."""
        return 1.0 - self.skeleton_volume / self.box_size**3

    @property
    def specific_surface(self) -> np.ndarray:
        """Surface per unit solid volume in the box, ``ΣA / ΣV`` [1/m]."""
        return self.solid_area / self.solid_volume

    @property
    def cgm_v(self) -> np.ndarray:
        """CGM-V share of the centred particle: ``V_i / ΣV`` (eq. 5.8)."""
        return self.own_volume / self.solid_volume

    @property
    def cgm_s(self) -> np.ndarray:
        """CGM-S share of the centred particle: ``A_i / ΣA`` (eq. 5.10)."""
        return self.own_area / self.solid_area

    @property
    def scaled_offset(self) -> np.ndarray:
        """Offsets rescaled to the model's cell side, ``offset × length_scale / L``, (M, 3)."""
        return self.offset * (self.length_scale / self.box_size)[:, None]

    def features(self) -> dict[str, np.ndarray]:
        """Every available input by name: the 7 of :data:`FEATURE_NAMES` and a few more."""
        off = self.scaled_offset
        return {
            "cgm_v": self.cgm_v,
            "cgm_s": self.cgm_s,
            "d_over_D": self.d_over_D,
            "porosity": self.porosity,
            "dx": off[:, 0],
            "dy": off[:, 1],
            "dz": off[:, 2],
            "abs_dx": np.abs(off[:, 0]),
            "abs_dy": np.abs(off[:, 1]),
            "abs_dz": np.abs(off[:, 2]),
            "porosity_skeleton": self.porosity_skeleton,
        }

    def matrix(self, names=FEATURE_NAMES) -> np.ndarray:
        """Inputs as an ``(M, len(names))`` array, columns in the order of ``names``."""
        missing = [n for n in names if n not in _FEATURES]
        if missing:
            raise ValueError(
                f"model feature(s) {missing} cannot be computed from bounding volumes; "
                f"available: {sorted(_FEATURES)}"
            )
        out = np.empty((len(self), len(names)))
        off = None
        for k, n in enumerate(names):
            if n in _OFFSETS:  # the offsets share one rescaling
                if off is None:
                    off = self.scaled_offset
                col = off[:, _OFFSETS[n]]
                out[:, k] = np.abs(col) if n.startswith("abs_") else col
            else:
                out[:, k] = getattr(self, n)
        return out


#: Names of :meth:`BoundingVolumes.features` (offsets: their column of ``scaled_offset``).
_OFFSETS = {"dx": 0, "dy": 1, "dz": 2, "abs_dx": 0, "abs_dy": 1, "abs_dz": 2}
_FEATURES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "porosity_skeleton", *_OFFSETS)


# --------------------------------------------------------------------------- inputs
def _positions_radii(positions, radii) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(positions, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (N, 3) in m, got shape {x.shape}")
    if r.shape != (len(x),):
        raise ValueError(
            f"radii must have shape (N,) = ({len(x)},) like positions, got shape {r.shape}"
        )
    bad = ~np.isfinite(x)
    if np.any(bad):
        i, k = np.argwhere(bad)[0]
        raise ValueError(
            f"positions[{i}, {k}] = {float(x[i, k])!r} is not finite; positions must be finite m"
        )
    bad = ~(np.isfinite(r) & (r > 0))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"radii[{i}] = {float(r[i])!r}: radii must be finite and > 0 m")
    return x, r


def _mask_or_indices(value, n: int, what: str) -> np.ndarray:
    """A boolean mask (n,) from a boolean mask or 1-D integer indices in [0, n).

    An integer array of length n holding only 0 and 1 with repeats is refused: it is almost
    surely a 0/1 mask (``(r < x).astype(int)``), which as indices would pick particles 0 and 1.
    """
    v = np.asarray(value)
    if v.size == 0 and v.dtype != bool:  # [] is float64: none
        return np.zeros(n, dtype=bool)
    if v.dtype == bool:
        if v.shape != (n,):
            raise ValueError(f"{what} mask must have shape ({n},), got shape {v.shape}")
        return v.copy()
    if not np.issubdtype(v.dtype, np.integer) or v.ndim != 1:
        raise ValueError(
            f"{what} must be a boolean mask or 1-D integer indices, got {v.dtype} "
            f"of shape {v.shape}"
        )
    if v.min() < 0 or v.max() >= n:
        raise ValueError(f"{what} indices must be in [0, {n}), got {int(v.min())}..{int(v.max())}")
    if n > 2 and len(v) == n and v.max() <= 1 and len(np.unique(v)) < n:
        raise ValueError(
            f"{what} holds {n} integers, all 0 or 1: a 0/1 mask, not indices? Pass a boolean "
            f"mask (e.g. .astype(bool)) or the indices (np.flatnonzero)"
        )
    out = np.zeros(n, dtype=bool)
    out[v] = True
    return out


def small_mask(radii, small=None, small_threshold: float = 0.5) -> np.ndarray:
    """Which particles are small (get the network's drag).

    Parameters
    ----------
    radii : array_like, shape (N,)
        Radii [m].
    small : array_like of bool or int, optional
        Explicit choice: a boolean mask (N,) or the indices of the small particles. Overrides
        ``small_threshold``.
    small_threshold : float
        Relative rule: a particle is small when its radius is below ``small_threshold`` times
        the largest radius of the assembly, in (0, 1]. The default 0.5 follows the study: above
        d/D ≈ 0.52 the CGM-S drag already matches the resolved one (Section 5.5).
    """
    r = np.asarray(radii, dtype=np.float64)
    n = len(r)
    if small is not None:
        return _mask_or_indices(small, n, "small")
    t = float(small_threshold)
    if not (math.isfinite(t) and 0 < t <= 1):
        raise ValueError(f"small_threshold={small_threshold!r} must be in (0, 1]")
    return r < t * r.max() if n else np.zeros(0, dtype=bool)


def box_sides(box_size, n: int, index: np.ndarray, ref_diameter: np.ndarray) -> np.ndarray:
    """Box sides [m] of the particles ``index``.

    ``box_size`` is a packing name (side = ``BOX_FACTORS[name] × ref_diameter``), None (the
    ``"SC"`` rule), a positive number [m] or an array of N of them.
    """
    if box_size is None:
        box_size = "SC"
    if isinstance(box_size, str):
        key = box_size.upper()
        key = "FCC" if key == "CCP" else key
        if key not in BOX_FACTORS:
            raise ValueError(
                f"box_size={box_size!r} is not a packing name {tuple(BOX_FACTORS)} ('CCP' = FCC) "
                "nor a side in m"
            )
        return BOX_FACTORS[key] * np.asarray(ref_diameter, dtype=np.float64)
    b = np.asarray(box_size, dtype=np.float64)
    if b.ndim == 0:
        b = np.full(len(index), float(b))
    elif b.shape == (n,):
        b = b[index]
    else:
        raise ValueError(f"box_size must be a scalar or have shape ({n},), got shape {b.shape}")
    bad = ~(np.isfinite(b) & (b > 0))
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        where = f" for particle {int(index[k])}" if np.ndim(box_size) else ""
        raise ValueError(f"box_size must be finite and > 0 m, got {float(b[k])!r}{where}")
    return b


def flow_frame(direction) -> np.ndarray:
    """Rotations taking flow directions onto +y by the smallest angle (Rodrigues).

    Parameters
    ----------
    direction : array_like, shape (3,) or (M, 3)
        Flow directions (any length; zero gives the identity).

    Returns
    -------
    numpy.ndarray, shape (3, 3) or (M, 3, 3)
        ``R`` with ``R @ u / |u| = (0, 1, 0)``; identity for ``u`` along +y or zero, the
        half-turn about z (x → −x, y → −y) for ``u`` along −y.
    """
    u = np.asarray(direction, dtype=np.float64)
    one = u.ndim == 1
    u = np.atleast_2d(u)
    # scaled by the largest component first: the norm of (1e-160, -1, 0) or of 1e200-sized
    # gradients neither underflows nor overflows
    big = np.max(np.abs(u), axis=1)
    zero = big == 0
    u = u / np.where(zero | ((big > 1e-150) & (big < 1e150)), 1.0, big)[:, None]
    u = u / np.where(zero, 1.0, np.linalg.norm(u, axis=1))[:, None]
    u[zero] = (0.0, 1.0, 0.0)
    # R = I + [v]x + [v]x² / (1 + c), v = u × e_y = (−uz, 0, ux), c = u · e_y; for c < 0,
    # 1 / (1 + c) = (1 − c) / |v|² keeps full precision near the half-turn
    vx, vz = -u[:, 2], u[:, 0]
    c = u[:, 1]
    v2 = vx * vx + vz * vz
    K = np.zeros((len(u), 3, 3))
    K[:, 0, 1], K[:, 1, 0] = -vz, vz
    K[:, 1, 2], K[:, 2, 1] = -vx, vx
    # within ~1e-100 of -y the half-turn itself (K K / v2 would over- or underflow)
    anti = (c < 0) & (v2 < 1e-200)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(c >= 0, 1.0 / (1.0 + np.maximum(c, 0.0)), (1.0 - c) / np.where(anti, 1.0, v2))
    R = np.eye(3)[None] + K + (K @ K) * f[:, None, None]
    R[anti] = np.diag([-1.0, -1.0, 1.0])
    return R[0] if one else R


# --------------------------------------------------------------------------- neighbours
class _ColumnGrid:
    """Candidate neighbours in axis-aligned cubes: points binned into columns in (x, y).

    The points are sorted by (column, z), so the candidates of a cube of half-width ``<= w``
    (the column width) in each of the 3 × 3 columns around it are one contiguous range, found
    with two ``searchsorted`` on a float key ``column · span + z / w``; no Python objects per
    pair (much faster than cKDTree's lists). Candidates are a superset (the key's rounding is
    covered by a margin): callers filter them exactly. Columns are numbered densely when there
    are few of them, else only the occupied ones (then looked up), which keeps the key small.
    """

    def __init__(self, pts: np.ndarray, w: float):
        self.lo = pts.min(axis=0)
        self.w = float(w)
        ij = np.floor((pts[:, :2] - self.lo[:2]) / self.w).astype(np.int64)
        self.nx, self.ny = (int(v) + 1 for v in ij.max(axis=0))
        raw = ij[:, 0] * self.ny + ij[:, 1]
        self.dense = self.nx * self.ny <= 4 * len(pts) + 1024
        if self.dense:
            col = raw
        else:
            self.occupied, col = np.unique(raw, return_inverse=True)
        z = (pts[:, 2] - self.lo[2]) / self.w
        self.span = float(z.max()) + 4.0  # > z range + 2 query half-widths (<= 1 in units of w)
        key = col * self.span + z
        self.order = np.argsort(key, kind="stable")
        self.keys = key[self.order]
        self.eps = 8.0 * float(np.spacing(max(abs(self.keys[-1]), 1.0)))

    def _column(self, cx, cy):
        ok = (cx >= 0) & (cx < self.nx) & (cy >= 0) & (cy < self.ny)
        raw = cx * self.ny + cy
        if self.dense:
            return raw, ok
        pos = np.minimum(np.searchsorted(self.occupied, raw), len(self.occupied) - 1)
        return pos, ok & (self.occupied[pos] == raw)

    def pairs(self, q: np.ndarray, hq: np.ndarray):
        """(query row, point index) of every point in the column ranges of the cubes."""
        m = len(q)
        ij = np.floor((q[:, :2] - self.lo[:2]) / self.w).astype(np.int64)
        z = (q[:, 2] - self.lo[2]) / self.w
        hw = hq / self.w
        zlo = z - hw - self.eps
        zhi = z + hw + self.eps
        starts = np.empty((m, 9), dtype=np.int64)
        ends = np.empty((m, 9), dtype=np.int64)
        k = 0
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                col, ok = self._column(ij[:, 0] + dx, ij[:, 1] + dy)
                base = col * self.span
                s = np.searchsorted(self.keys, base + zlo, side="left")
                e = np.searchsorted(self.keys, base + zhi, side="right")
                starts[:, k] = s
                ends[:, k] = np.where(ok, e, s)
                k += 1
        cnt = ends - starts
        s, n = starts.ravel(), cnt.ravel()
        qi = np.repeat(np.arange(m), cnt.sum(axis=1))  # a query's columns are consecutive
        pos = np.arange(len(qi)) + np.repeat(s - (np.cumsum(n) - n), n)
        return qi, self.order[pos]

    def column_key(self, q: np.ndarray) -> np.ndarray:
        """A sort key of points ``q`` by column, then z: an order with good memory locality."""
        ij = np.floor((q[:, :2] - self.lo[:2]) / self.w).astype(np.int64)
        return (ij[:, 0] * self.ny + ij[:, 1]) * self.span + (q[:, 2] - self.lo[2]) / self.w


def _pairs(tree: cKDTree, points: np.ndarray, radius: np.ndarray, p: float):
    """Candidate pairs (query row, particle) within ``radius`` (per row) in the p-norm."""
    lists = tree.query_ball_point(points, radius, p=p, return_sorted=False)
    counts = np.fromiter(map(len, lists), dtype=np.intp, count=len(lists))
    if counts.sum() == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    j = np.concatenate(lists).astype(np.intp, copy=False)
    return np.repeat(np.arange(len(points)), counts), j


def _nearest_large(
    x: np.ndarray, r: np.ndarray, large: np.ndarray, query: np.ndarray, threads=None
):
    """Nearest large particle (smallest surface gap; ties to the lowest index) of ``query``."""
    large_idx = np.flatnonzero(large)
    out = np.full(len(query), -1, dtype=np.intp)
    if len(large_idx) == 0 or len(query) == 0:
        return out
    rl = r[large_idx]
    rmax = float(rl.max())
    tol = _TIE_RTOL * 2.0 * rmax
    from . import _ckernel

    lib = _ckernel.load()
    if lib is not None:  # a cell grid searched ring by ring, in C
        return _ckernel.nearest_large(lib, x, r, large_idx, query, tol, threads)
    tree = cKDTree(x[large_idx])
    todo = np.arange(len(query))
    k = min(4, len(large_idx))
    while len(todo):
        d, j = tree.query(x[query[todo]], k=k)
        d = d.reshape(len(todo), k)
        j = j.reshape(len(todo), k)
        gap = d - rl[j]
        gmin = gap.min(axis=1)
        glob = large_idx[j]
        tied = gap <= gmin[:, None] + tol
        best = np.where(tied, glob, np.iinfo(np.intp).max).min(axis=1)
        # a sphere beyond the k-th centre has a gap >= d_k - rmax: settled when that is larger
        settled = (d[:, -1] - rmax > gmin + tol) | (k >= len(large_idx))
        out[todo[settled]] = best[settled]
        todo = todo[~settled]
        k = min(4 * k, len(large_idx))
    return out


# --------------------------------------------------------------------------- box sums
def _box_sums(x, r, large, centre, side, R, single: bool, threads=None):
    """Sums over the particles in boxes of side ``side`` centred on particles ``centre``.

    ``R`` is (3, 3) if ``single`` (one flow frame for all boxes) else (M, 3, 3).
    Returns solid volume, solid area, skeleton volume, own volume, own area, each (M,).
    Large and small particles are searched in separate trees, each with its own radius margin.
    With one frame the C kernel does it all (:func:`._ckernel.box_sums`), unless
    ``DRAGNET_KERNEL=numpy`` or it cannot be built.
    """
    m = len(centre)
    if m == 0:
        return np.zeros((5, m))
    if not single:
        y = x
    elif np.array_equal(R, np.eye(3)):  # flow along +y: x @ I.T == x exactly, spare the copy
        y = x
    else:
        y = x @ R.T
    if single:
        from . import _ckernel  # here: importing the package loads no ctypes, builds nothing

        lib = _ckernel.load()
        if lib is not None:
            return _ckernel.box_sums(lib, y, r, large, centre, 0.5 * side, threads)
    out = np.zeros((5, m))
    # the centred particle itself, at the centre of its box
    h_all = 0.5 * side
    own_v, own_a = _volume_area(
        np.zeros((m, 3)), r[centre], -h_all[:, None] * np.ones(3), h_all[:, None] * np.ones(3)
    )
    out[3], out[4] = own_v, own_a
    groups = []
    for sel in (large, ~large):
        gi = np.flatnonzero(sel)
        if len(gi):
            rmax = float(r[gi].max())
            finder = _ColumnGrid(y[gi], float(h_all.max()) + rmax) if single else cKDTree(y[gi])
            groups.append((gi, finder, rmax, bool(sel is large)))
    vol_p = (4.0 / 3.0 * math.pi) * r**3
    area_p = (4.0 * math.pi) * r**2
    yx, yy, yz = (np.ascontiguousarray(y[:, k]) for k in range(3))
    # process the boxes in column order: neighbouring queries share memory (2x faster)
    finder0 = groups[0][1]
    if single:
        visit = np.argsort(finder0.column_key(y[centre]), kind="stable")
    else:
        visit = np.arange(m)
    for s in range(0, m, _QUERY_CHUNK):
        rows = visit[s : s + _QUERY_CHUNK]
        c = centre[rows]
        h = h_all[rows]
        yc = y[c]
        cx, cy, cz = yx[c], yy[c], yz[c]
        nrow = len(rows)
        for gi, finder, rmax, is_large in groups:
            if single:  # boxes aligned with the grid: a cube of the box plus a radius
                qi, jl = finder.pairs(yc, h + rmax)
                j = gi[jl]
                ax = np.abs(yx[j] - cx[qi])
                ay = np.abs(yy[j] - cy[qi])
                az = np.abs(yz[j] - cz[qi])
            else:  # rotated boxes: Euclidean ball around the box
                qi, jl = _pairs(finder, yc, math.sqrt(3.0) * h + rmax, 2.0)
                j = gi[jl]
                q = np.abs(np.einsum("pab,pb->pa", R[rows[qi]], y[j] - yc[qi]))
                ax, ay, az = q[:, 0], q[:, 1], q[:, 2]
            rj = r[j]
            d = np.maximum(np.maximum(ax, ay), az) - h[qi]  # Chebyshev distance to the box
            ins = np.flatnonzero(d <= -rj)  # wholly inside
            cut = np.flatnonzero(np.abs(d) < rj)  # crossing the box surface
            # (astype: bincount of nothing returns integers)
            vol = np.bincount(qi[ins], vol_p[j[ins]], nrow).astype(np.float64, copy=False)
            area = np.bincount(qi[ins], area_p[j[ins]], nrow).astype(np.float64, copy=False)
            for t in range(0, len(cut), _GEOM_CHUNK):
                cs = cut[t : t + _GEOM_CHUNK]
                rc = rj[cs]
                inv = 1.0 / rc
                hu = h[qi[cs]] * inv
                if np.all(hu >= 1.0):
                    v, a = _cut_centred_unit(ax[cs] * inv, ay[cs] * inv, az[cs] * inv, hu)
                else:  # a ball wider than the box: the general inclusion–exclusion
                    u = np.stack([ax[cs], ay[cs], az[cs]], axis=1) * inv[:, None]
                    v, a = _cut_unit(-hu[:, None] - u, hu[:, None] - u)
                qc = qi[cs]
                vol += np.bincount(qc, v * rc**3, nrow)
                area += np.bincount(qc, a * rc**2, nrow)
            out[0, rows] += vol
            out[1, rows] += area
            if is_large:
                out[2, rows] += vol
    return out


def _frame_arg(R, single: bool):
    """The rotation argument of :func:`_box_sums`: one (3, 3) frame if ``single``, else all."""
    return R[0] if single and len(R) else R


def _frames(flow_direction, n: int, index: np.ndarray):
    u = np.asarray(flow_direction, dtype=np.float64)
    if u.shape == (3,):
        if not np.all(np.isfinite(u)):
            raise ValueError("flow_direction must be finite")
        return np.broadcast_to(flow_frame(u), (len(index), 3, 3)), True
    elif u.shape == (n, 3):
        u = u[index]
    else:
        raise ValueError(f"flow_direction must have shape (3,) or ({n}, 3), got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("flow_direction must be finite")
    if len(u) == 0:
        return np.zeros((0, 3, 3)), True
    if np.all(u == u[0]):  # one direction for all: one rotation
        return np.broadcast_to(flow_frame(u[0]), (len(u), 3, 3)), True
    R = flow_frame(u)
    return R, bool(np.all(np.abs(R - R[:1]) <= 1e-14))


def _prepare(x, r, large, idx, flow_direction, box_size, nearest=True, threads=None):
    """Frames, nearest large particles and box sides of the boxes centred on ``idx``."""
    n = len(x)
    R, single = _frames(flow_direction, n, idx)
    if nearest:
        near = _nearest_large(x, r, large, idx, threads)
    else:
        near = np.full(len(idx), -1, dtype=np.intp)
    has = near >= 0
    safe = np.maximum(near, 0)
    ref_d = np.where(has, 2.0 * r[safe], 2.0 * r[idx])
    side = box_sides(box_size, n, idx, ref_d)
    return R, single, near, side


def _finish(x, r, idx, R, single, near, side, sums, length_scale) -> BoundingVolumes:
    has = near >= 0
    safe = np.maximum(near, 0)
    if single and len(idx) and has.all():  # the common case: no masks, no copies
        off = x[idx] - x[near]
        if not np.array_equal(R[0], np.eye(3)):
            off = off @ R[0].T
    else:
        off = np.full((len(idx), 3), np.nan)
        if np.any(has):
            diff = x[idx[has]] - x[near[has]]
            off[has] = diff @ R[0].T if single else np.einsum("pab,pb->pa", R[has], diff)
    return BoundingVolumes(
        index=idx,
        box_size=side,
        solid_volume=sums[0],
        solid_area=sums[1],
        skeleton_volume=sums[2],
        own_volume=sums[3],
        own_area=sums[4],
        nearest=near,
        offset=off,
        d_over_D=np.where(has, r[idx] / r[safe], np.nan),
        rotation=R,
        length_scale=length_scale,
    )


def _check_threads(threads) -> None:
    if threads is not None:
        from ._ckernel import threads as _threads

        _threads(threads)  # a bad value fails whichever path runs (C kernel or numpy)


def _boxes(x, r, large, idx, flow_direction, box_size, length_scale, nearest=True, threads=None):
    """Validated-input core of :func:`bounding_volumes`."""
    _check_threads(threads)
    R, single, near, side = _prepare(x, r, large, idx, flow_direction, box_size, nearest, threads)
    sums = _box_sums(x, r, large, idx, side, _frame_arg(R, single), single, threads)
    return _finish(x, r, idx, R, single, near, side, sums, length_scale)


def _boxes_pair(x, r, large, si, li, flow_direction, box_size, length_scale, threads=None):
    """Boxes of the particles ``si`` (with their nearest large particle) and ``li`` (without).

    With one flow frame for all the boxes, the box sums of both sets come from one pass over
    the assembly (one cell grid per group, neighbouring boxes of both sets visited together).
    """
    _check_threads(threads)
    a = _prepare(x, r, large, si, flow_direction, box_size, True, threads)
    b = _prepare(x, r, large, li, flow_direction, box_size, False, threads)
    (Ra, sa, _, side_a), (Rb, sb, _, side_b) = a, b
    one = sa and sb and (not len(Ra) or not len(Rb) or np.array_equal(Ra[0], Rb[0]))
    if one and len(si) and len(li):
        both = np.concatenate([si, li])
        sides = np.concatenate([side_a, side_b])
        sums = _box_sums(x, r, large, both, sides, _frame_arg(Ra, True), True, threads)
        sums_a, sums_b = sums[:, : len(si)], sums[:, len(si) :]
    else:
        sums_a = _box_sums(x, r, large, si, side_a, _frame_arg(Ra, sa), sa, threads)
        sums_b = _box_sums(x, r, large, li, side_b, _frame_arg(Rb, sb), sb, threads)
    return (
        _finish(x, r, si, *a, sums_a, length_scale),
        _finish(x, r, li, *b, sums_b, length_scale),
    )


def bounding_volumes(
    positions,
    radii,
    flow_direction=(0.0, 1.0, 0.0),
    *,
    index=None,
    small=None,
    small_threshold: float = 0.5,
    box_size=None,
    length_scale: float = DEFAULT_LENGTH_SCALE,
    nearest: bool = True,
    threads: int | None = None,
) -> BoundingVolumes:
    """Bounding-volume descriptors of the small particles of an assembly (the network inputs).

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle centres [m].
    radii : array_like, shape (N,)
        Particle radii [m], > 0.
    flow_direction : array_like, shape (3,) or (N, 3)
        Direction of the flow, i.e. of −∇p (any length), one for all or one per particle.
    index : array_like of int, optional
        Particles to centre boxes on; default: the small ones.
    small, small_threshold
        Which particles are small (the others are large); see :func:`small_mask`.
    box_size : str, float or array_like, optional
        Box side: packing name ("SC", "BCC", "FCC"; side = factor × diameter of the nearest
        large particle), a side in m, or one per particle. Default "SC" (two diameters).
    length_scale : float
        Cell side [m] the scaled offsets refer to (the model's ``length_scale``).
    nearest : bool
        Search the nearest large particle (needed for d/D, the offsets and the packing rule).
    threads : int, optional
        Threads of the C kernel (default ``DRAGNET_THREADS``, else the usable cores, at most
        8); results agree to round-off whatever the count.

    Returns
    -------
    BoundingVolumes
        One row per box, in the order of ``index``.
    """
    x, r = _positions_radii(positions, radii)
    n = len(x)
    is_small = small_mask(r, small, small_threshold)
    large = ~is_small
    if index is None:
        idx = np.flatnonzero(is_small)
    else:
        idx = np.asarray(index)
        if idx.dtype == bool:  # a mask, not the indices 0 and 1
            if idx.shape != (n,):
                raise ValueError(f"index mask must have shape ({n},), got shape {idx.shape}")
            idx = np.flatnonzero(idx)
        elif idx.size == 0:
            idx = np.zeros(0, dtype=np.intp)
        elif not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"index must be integer indices or a boolean mask, got {idx.dtype}")
        idx = idx.astype(np.intp, copy=False)
    if idx.ndim != 1 or (idx.size and (idx.min() < 0 or idx.max() >= n)):
        raise ValueError(f"index must be a 1-D array of particle indices in [0, {n})")
    ls = float(length_scale)
    if not (math.isfinite(ls) and ls > 0):
        raise ValueError(f"length_scale={length_scale!r} must be finite and > 0 m")
    return _boxes(x, r, large, idx, flow_direction, box_size, ls, nearest, threads)
