"""``predict_drag``: fluid drag on every particle of a DEM assembly from the drag network.

Small particles get the network's drag from their bounding-volume inputs (:mod:`._features`);
large ones get the CGM-S drag of their own box. See :func:`predict_drag`.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ._features import _boxes_pair, _mask_or_indices, _positions_radii, small_mask

__all__ = [
    "OUT_OF_RANGE_POLICIES",
    "DragInfo",
    "default_model",
    "predict_drag",
    "release_kernel_memory",
]

log = logging.getLogger(__name__)

#: What to do with a small particle whose inputs leave the model's training range.
OUT_OF_RANGE_POLICIES = ("cgm_s", "clip", "raise")


@dataclass(frozen=True)
class DragInfo:
    """What one :func:`predict_drag` call did.

    Attributes
    ----------
    policy : str
        Out-of-range policy used (``"cgm_s"``, ``"clip"`` or ``"raise"``).
    n_particles, n_small, n_large : int
        Particles in all, and the target particles given the network's drag (small) or CGM-S
        (large).
    n_out_of_range : int
        Small particles with at least one input outside the training range (tolerance
        included); they got CGM-S (``"cgm_s"``) or clipped inputs (``"clip"``). This count,
        ``out_of_range`` and ``n_no_large`` leave out the particles whose pressure gradient is
        zero: they get no force whatever their inputs.
    out_of_range : dict of str to int
        Per input name, the small particles (with a large neighbour) for which it is out of
        range.
    n_no_large : int
        Small particles without a large particle in the assembly (no d/D, no offsets): they get
        CGM-S under every policy but ``"raise"``; included in ``n_out_of_range``.
    n_network : int
        Small particles whose drag came from the network.
    box_size : tuple of float
        Smallest and largest box side used [m] (NaN without boxes).
    timings : dict of str to float
        Wall-clock seconds: ``features`` (the boxes of small and large particles, one pass, and
        the network's inputs), ``network`` (range checks and the network), ``total``.
    """

    policy: str
    n_particles: int
    n_small: int
    n_large: int
    n_out_of_range: int
    out_of_range: dict = field(default_factory=dict)
    n_no_large: int = 0
    n_network: int = 0
    box_size: tuple = (math.nan, math.nan)
    timings: dict = field(default_factory=dict)


@lru_cache(maxsize=1)
def default_model():
    """The shipped default drag model, ``dragnet.ann.load_model(None)``, loaded once."""
    from dragnet.ann import load_model

    return load_model(None)


def release_kernel_memory() -> None:
    """Free the scratch memory the C kernel keeps between calls.

    :func:`predict_drag` keeps the memory of its cell grids and thread buffers for the next
    call (a DEM loop calls it with about the same assembly every time), up to about twice what
    the largest call so far needed (~200 bytes per particle). Call this when no more calls
    follow, or after one much larger than the next ones; the next call allocates it again.
    """
    from . import _ckernel

    _ckernel.release()


def _gradient(pressure_gradient, n: int) -> np.ndarray:
    g = np.asarray(pressure_gradient, dtype=np.float64)
    if g.shape != (3,) and g.shape != (n, 3):
        raise ValueError(
            f"pressure_gradient must have shape (3,) or (N, 3) = ({n}, 3) in Pa/m, "
            f"got shape {g.shape}"
        )
    bad = ~np.isfinite(g)
    if np.any(bad):
        where = tuple(int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"pressure_gradient[{', '.join(map(str, where))}] = {float(g[where])!r} is not "
            "finite; it must be finite Pa/m"
        )
    return g


def _targets(targets, n: int) -> np.ndarray:
    if targets is None:
        return np.ones(n, dtype=bool)
    return _mask_or_indices(targets, n, "targets")


def _check_surface(bv, idx, r, rows=None) -> None:
    """Refuse boxes without solid surface (a box inside a sphere): their CGM-S is 0 / 0."""
    area = bv.solid_area if rows is None else bv.solid_area[rows]
    side = bv.box_size if rows is None else bv.box_size[rows]
    bad = ~(area > 1e-9 * side**2)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        i = int(idx[k])
        raise ValueError(
            f"the box of particle {i} (side {float(side[k]):.6g} m) lies inside a sphere (no "
            f"solid surface in it; particle diameter {2 * float(r[i]):.6g} m): its CGM-S "
            f"drag is undefined; use a box side of at least the particle's diameter"
        )


#: Rows per thread below which the network runs on one thread.
_ROWS_PER_THREAD = 16384


def _predict_rows(model, X: np.ndarray, threads) -> np.ndarray:
    """``model.predict(X)`` as a flat float64 array.

    A :class:`dragnet.ann.DragModel` on many rows runs on several threads, each on a run of
    whole chunks of its ``predict`` (numpy releases the GIL); values agree with one thread to
    round-off (BLAS may sum a short block differently).
    """
    from dragnet.ann import DragModel

    from ._ckernel import threads as _threads

    t = min(_threads(threads), len(X) // _ROWS_PER_THREAD) if type(model) is DragModel else 1
    if t <= 1:
        return np.asarray(model.predict(X), dtype=np.float64).reshape(-1)
    from concurrent.futures import ThreadPoolExecutor

    from dragnet.ann._model import _PREDICT_CHUNK

    chunks = -(-len(X) // _PREDICT_CHUNK)
    bounds = [min(len(X), _PREDICT_CHUNK * (chunks * k // t)) for k in range(t + 1)]
    with ThreadPoolExecutor(t) as pool:
        parts = pool.map(lambda k: model.predict(X[bounds[k] : bounds[k + 1]]), range(t))
        return np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts])


def _check_model(model):
    for attr in ("feature_names", "input_min", "input_max", "length_scale", "predict"):
        if not hasattr(model, attr):
            raise ValueError(f"model {model!r} has no attribute {attr!r}")
    names = tuple(model.feature_names)
    lo = np.asarray(model.input_min, dtype=np.float64).reshape(-1)
    hi = np.asarray(model.input_max, dtype=np.float64).reshape(-1)
    if lo.shape != (len(names),) or hi.shape != (len(names),):
        raise ValueError(
            f"model.input_min / input_max must have one entry per feature name "
            f"({len(names)}), got shapes {lo.shape} and {hi.shape}"
        )
    ls = float(model.length_scale)
    if not (math.isfinite(ls) and ls > 0):
        raise ValueError(f"model.length_scale={ls!r} must be finite and > 0 m")
    return names, lo, hi, ls


def predict_drag(
    positions,
    radii,
    pressure_gradient,
    *,
    model=None,
    small=None,
    small_threshold: float = 0.5,
    box_size=None,
    targets=None,
    out_of_range: str = "cgm_s",
    range_tol: float = 1e-3,
    return_info: bool = False,
    threads: int | None = None,
):
    """Fluid drag [N] on every particle of an assembly, from the drag network.

    Small particles: the network's normalised drag ``f = F / (|∇p| L³)`` (= F / (ΔP L²) of the
    unit cell, ΔP = |∇p| L), predicted from the inputs of a box of side L centred on the
    particle (:func:`bounding_volumes`), so ``F = f |∇p| L³``. Large particles: CGM-S on their
    own box (eq. 5.12 with the box as the REV), ``F = |∇p| L³ A_i / ΣA``, with ``A_i`` the
    particle's surface and ``ΣA`` all the surface inside its box. Every force points along
    −∇p, the flow direction (the network predicts only the component along the flow). In
    Stokes flow the drag at a given pressure gradient does not depend on the viscosity, so
    there is no μ argument.

    Parameters
    ----------
    positions : array_like, shape (N, 3)
        Particle centres [m].
    radii : array_like, shape (N,)
        Particle radii [m], finite and > 0.
    pressure_gradient : array_like, shape (3,) or (N, 3)
        Driving pressure gradient ∇p − ρ_w g [Pa/m] (hydrostatic part removed: buoyancy is
        not drag), one for all particles or one per particle (e.g. from a Darcy model).
        A zero gradient gives zero force (and the particle's box the flow frame of the first
        particle with a gradient: one direction for all the others keeps the fast path).
    model : optional
        Drag model with ``feature_names``, ``input_min``, ``input_max``, ``length_scale`` and
        ``predict(X) -> (N,)``; default :func:`default_model` (loaded once, then cached).
    small : array_like of bool or int, optional
        Explicit small particles (mask or indices); overrides ``small_threshold``.
    small_threshold : float
        A particle is small when its radius is below this fraction of the largest radius in
        the assembly, in (0, 1]; default 0.5 (the study: above d/D ≈ 0.52 CGM-S already agrees
        with the resolved drag).
    box_size : str, float or array_like, optional
        Box side: a packing name ("SC", "BCC", "FCC"/"CCP": side = factor × D of the nearest
        large particle, the unit-cell side of that packing: 2 D, 2 D/√3, √2 D; for a large
        particle its own D), a side in m, or one per particle (N,). Default "SC".
    targets : array_like of bool or int, optional
        Only these particles (mask or indices) get a force; the others count only as
        neighbours and get zero (e.g. a fixed skeleton). Default: all.
    out_of_range : {"cgm_s", "clip", "raise"}
        Small particles whose inputs leave ``[input_min, input_max]`` (widened by
        ``range_tol``): fall back to CGM-S of their box, clip the inputs to the range, or
        raise ValueError.
    range_tol : float
        Tolerance, as a fraction of each input's training span, >= 0.
    return_info : bool
        Also return a :class:`DragInfo` (it is logged at debug level in any case).
    threads : int, optional
        Threads of the C kernel of the box sums, and of the network when ``model`` is a
        :class:`dragnet.ann.DragModel` with many rows (default ``DRAGNET_THREADS``, else the
        usable cores, at most 8). Results agree to round-off whatever the count.

    Returns
    -------
    forces : numpy.ndarray, shape (N, 3)
        Drag on each particle [N].
    info : DragInfo
        Only if ``return_info``.

    Raises
    ------
    ValueError
        Bad shapes, NaN/inf, radii <= 0, an unknown policy, or (``"raise"``) inputs out of the
        training range.
    """
    t0 = time.perf_counter()
    if out_of_range not in OUT_OF_RANGE_POLICIES:
        raise ValueError(f"out_of_range={out_of_range!r} is not one of {OUT_OF_RANGE_POLICIES}")
    tol = float(range_tol)
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"range_tol={range_tol!r} must be finite and >= 0")
    x, r = _positions_radii(positions, radii)
    n = len(x)
    g = _gradient(pressure_gradient, n)
    is_small = small_mask(r, small, small_threshold)
    large = ~is_small
    if model is None:
        model = default_model()
    names, in_lo, in_hi, length_scale = _check_model(model)
    if g.ndim == 1:  # one gradient for all: scalars and one direction, no (N, 3) temporaries
        # the norm as the (N, 3) path sums it (a 1-D norm may differ in the last bit)
        gn = float(np.linalg.norm(g[None], axis=1)[0])
        gnorm = np.full(n, gn)
        zero = np.full(n, gn == 0.0)
        flow = -g  # fluid flows down the gradient and drags the particles with it
        unit = np.broadcast_to(flow / (gn if gn > 0 else 1.0) + 0.0, (n, 3))  # + 0.0: no -0.0
    else:
        gnorm = np.linalg.norm(g, axis=1)
        flow = -g
        unit = flow / np.where(gnorm > 0, gnorm, 1.0)[:, None] + 0.0
        zero = gnorm == 0
        if zero.any() and not zero.all():
            # a particle without gradient gets no force whatever its box: give its box the frame
            # of a driven particle, so that one flow direction for all the driven ones still
            # means one frame for all boxes (the fast path; e.g. fines that left a column)
            flow = np.where(zero[:, None], flow[int(np.argmin(zero))], flow)
    forces = np.zeros((n, 3))
    timings = {}

    # ------------------------------------------------ bounding volumes (small and large boxes)
    t1 = time.perf_counter()
    want = _targets(targets, n)
    si = np.flatnonzero(is_small & want)
    li = np.flatnonzero(large & want)
    bv, bl = _boxes_pair(x, r, large, si, li, flow, box_size, length_scale, threads=threads)
    has, side = bv.nearest >= 0, bv.box_size
    X = bv.matrix(names)
    timings["features"] = time.perf_counter() - t1

    # ---------------------------------------------------------------- small particles
    t2 = time.perf_counter()
    pad = tol * (in_hi - in_lo)
    # a NaN input fails both comparisons: out of range
    bad = ~((X >= in_lo - pad) & (X <= in_hi + pad))
    bad &= has[:, None]
    row_bad = bad.any(axis=1) | ~has  # no large particle: d/D and offsets undefined
    # a particle without gradient gets no force whatever its inputs: nothing to refuse or
    # count
    live = ~zero[si]
    counted = row_bad & live
    per_feature = {
        nm: int(c) for nm, c in zip(names, (bad & live[:, None]).sum(axis=0), strict=True)
    }
    if out_of_range == "raise" and np.any(counted):
        i = int(np.flatnonzero(counted)[0])
        k = int(np.argmax(bad[i]))
        what = (
            "has no large particle in the assembly"
            if not has[i]
            else f"{names[k]} = {float(X[i, k])!r} outside the training range "
            f"[{float(in_lo[k])!r}, {float(in_hi[k])!r}] (tolerance {tol} of the span)"
        )
        raise ValueError(
            f"{int(counted.sum())} small particle(s) out of the model's range; first: "
            f"particle {int(si[i])} {what}; per input: "
            f"{ {k: v for k, v in per_feature.items() if v} }"
        )
    if out_of_range == "clip":
        use_net = has & np.all(np.isfinite(X), axis=1)
        np.maximum(X, in_lo, out=X)  # = np.clip (NaN stays NaN), in place
        np.minimum(X, in_hi, out=X)
    else:
        use_net = ~row_bad
    use_net &= live  # no gradient, no force: the network is not asked (nor counted)
    fallback = ~use_net & live  # particles without gradient get no force: nothing to check
    _check_surface(bv, si[fallback], r, rows=fallback)
    with np.errstate(divide="ignore", invalid="ignore"):  # rows without surface use the net
        f_small = np.array(bv.cgm_s, dtype=np.float64)  # CGM-S fallback
    n_net = int(use_net.sum())
    if n_net:
        pred = _predict_rows(model, X if n_net == len(X) else X[use_net], threads)
        if pred.shape != (n_net,):
            raise ValueError(f"model.predict returned shape {pred.shape}, expected (N,)")
        if not np.all(np.isfinite(pred)):
            i = int(si[use_net][np.flatnonzero(~np.isfinite(pred))[0]])
            raise ValueError(f"model.predict returned a non-finite drag (first: particle {i})")
        f_small[use_net] = pred
    timings["network"] = time.perf_counter() - t2
    f_small[~live] = 0.0  # no gradient, no force (its CGM-S may be 0 / 0)
    forces[si] = (f_small * gnorm[si] * side**3)[:, None] * unit[si]

    # ---------------------------------------------------------------- large particles
    # CGM-S of the own box: the part of the own surface inside it over all surface inside it
    # (the whole sphere for the packing-name boxes, which hold their centre sphere)
    side_l = bl.box_size
    live_l = ~zero[li]
    _check_surface(bl, li[live_l], r, rows=live_l)
    with np.errstate(divide="ignore", invalid="ignore"):
        f_large = np.where(live_l, bl.cgm_s, 0.0)  # no gradient, no force
    forces[li] = (f_large * gnorm[li] * side_l**3)[:, None] * unit[li]
    if not np.all(np.isfinite(forces)):
        i = int(np.flatnonzero(~np.all(np.isfinite(forces), axis=1))[0])
        raise ValueError(
            f"non-finite drag on particle {i} (pressure gradient "
            f"{np.broadcast_to(g, (n, 3))[i].tolist()} Pa/m, radius "
            f"{float(r[i])!r} m)"
        )
    timings["total"] = time.perf_counter() - t0

    sides = np.concatenate([side, side_l])
    info = DragInfo(
        policy=out_of_range,
        n_particles=n,
        n_small=len(si),
        n_large=len(li),
        n_out_of_range=int(counted.sum()),
        out_of_range=per_feature,
        n_no_large=int((~has & live).sum()),
        n_network=n_net,
        box_size=(float(sides.min()), float(sides.max())) if len(sides) else (math.nan, math.nan),
        timings=timings,
    )
    log.debug("predict_drag: %s", info)
    return (forces, info) if return_info else forces
