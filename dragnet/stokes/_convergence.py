"""Mesh-convergence study of the small-sphere drag: observed order, Richardson estimate, GCI.

The estimate follows Celik et al. (2008), "Procedure for estimation and reporting of
uncertainty due to discretization in CFD applications", J. Fluids Eng. 130, 078001: the
refinement ratios are the effective ones of the meshes, ``r = (N_fine / N_coarse)^(1/3)`` from
their cell counts (a size field scaled by 1/1.2 gives r ≈ 1.14–1.16 here, not 1.2), the
observed order p solves the three-level relation for unequal ratios, and the grid convergence
index (GCI, Roache 1998) adds a safety factor: 1.25 with an observed order, 3 with an assumed
one.
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, replace

from dragnet.unitcells import RESOLUTIONS, MeshParams, UnitCell

from ._results import StokesParams

__all__ = [
    "ORDER_RANGE",
    "ConvergenceLevel",
    "ConvergenceStudy",
    "analyse_levels",
    "convergence_study",
    "richardson",
]

log = logging.getLogger(__name__)

#: Observed orders outside this range are clamped into it (and count as assumed).
ORDER_RANGE = (0.5, 6.0)
#: GCI safety factors: observed order (three levels), assumed order (Roache 1998).
SAFETY_OBSERVED, SAFETY_ASSUMED = 1.25, 3.0


@dataclass(frozen=True)
class ConvergenceLevel:
    """One mesh level of a study.

    Attributes
    ----------
    scale : float
        Mesh-size factor (``MeshParams.scale``) the level was meshed with; in a study that
        refines the skeleton alone (``refine="skeleton"``), the factor on ``h_large``.
    n_cells, n_dofs : int
        Mesh size.
    drag : float
        Normalised small-sphere drag F_y / (ΔP L²), variational form.
    drag_surface : float
        The same by the raw surface integral.
    balance_error : float
        Surface-integral force-balance error.
    error_estimate : float
        |drag − extrapolated| / |extrapolated| (NaN when no extrapolation is possible).
    wall_time_s : float
        Time of the solve incl. meshing [s].
    gci : float
        Grid convergence index: ``error_estimate`` × the safety factor of the study (1.25
        with the observed order, 3 with an assumed one).
    """

    scale: float
    n_cells: int
    n_dofs: int
    drag: float
    drag_surface: float
    balance_error: float
    error_estimate: float
    wall_time_s: float
    gci: float = float("nan")


@dataclass(frozen=True)
class ConvergenceStudy:
    """Result of :func:`convergence_study` (or :func:`analyse_levels`).

    Attributes
    ----------
    levels : tuple of ConvergenceLevel
        Coarse to fine.
    order : float
        Observed order p from the three finest levels (NaN when they oscillate).
    extrapolated : float
        Richardson-extrapolated normalised drag (with ``order_used``).
    assumed_order : bool
        True when ``order`` was not usable as it is (outside :data:`ORDER_RANGE`, or the
        differences change sign) and ``order_used`` is a clamped or fallback order.
    order_used : float
        The order of the extrapolation: ``order`` if usable, else ``order`` clamped into
        :data:`ORDER_RANGE` (monotone differences), else the fallback order (oscillation).
    ratios : tuple of float
        Refinement ratios of the three finest levels (coarse/mid, mid/fine): effective ones from
        their cell counts, or those given to :func:`analyse_levels` (nominal ones of a
        ``refine="skeleton"`` study).
    behaviour : str
        ``"converging"`` (monotone differences, observed order > 0), ``"diverging"``
        (monotone, order <= 0), ``"oscillating"`` (the differences change sign) or ``"flat"``
        (a zero difference: more likely cancelling errors than none, so the levels' error
        estimates are NaN).
    safety_factor : float
        GCI safety factor used (1.25 or 3).
    """

    levels: tuple[ConvergenceLevel, ...]
    order: float
    extrapolated: float
    assumed_order: bool
    order_used: float = float("nan")
    ratios: tuple[float, ...] = ()
    behaviour: str = ""
    safety_factor: float = float("nan")


#: Largest refinement ratio between two levels.
R_MAX = 100.0


def _ratio_pair(r) -> tuple[float, float]:
    if isinstance(r, numbers.Real):
        r1 = r2 = float(r)
    else:
        r1, r2 = (float(v) for v in r)
    for v in (r1, r2):
        if not (math.isfinite(v) and 1 < v <= R_MAX):  # r^p for |p| <= 60 stays finite
            raise ValueError(f"refinement ratio {v!r} must be finite and in (1, {R_MAX:g}]")
    return r1, r2


def _observed_order(e1: float, e2: float, r1: float, r2: float) -> float:
    """The order p with e1 / e2 = r2^p (r1^p − 1) / (r2^p − 1) (f = f∞ + C hᵖ, 3 levels)."""

    def g(p):
        if abs(p) < 1e-12:
            return math.log(math.log(r1) / math.log(r2))
        return p * math.log(r2) + math.log((r1**p - 1.0) / (r2**p - 1.0))

    target = math.log(e1 / e2)
    lo, hi = -60.0, 60.0  # g increases with p; beyond this range p is clamped anyway
    if target <= g(lo):
        return lo
    if target >= g(hi):
        return hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if g(mid) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def richardson(
    f_coarse: float,
    f_mid: float,
    f_fine: float,
    r,
    fallback_order: float = 2.0,
    order_range: tuple[float, float] = ORDER_RANGE,
):
    """Observed order and Richardson extrapolation from three levels.

    f = f∞ + C hᵖ on levels with ratios r₁ = h_coarse/h_mid, r₂ = h_mid/h_fine:

        (f_coarse − f_mid) / (f_mid − f_fine) = r₂ᵖ (r₁ᵖ − 1) / (r₂ᵖ − 1),
        f∞ = f_fine + (f_fine − f_mid) / (r₂ᵖ − 1)

    (for r₁ = r₂ = r: p = ln((f₁ − f₂)/(f₂ − f₃)) / ln r; Roache 1998, Celik et al. 2008).

    Parameters
    ----------
    f_coarse, f_mid, f_fine : float
        The quantity on the three levels.
    r : float or (float, float)
        Refinement ratio, or the pair (r₁, r₂); each > 1.
    fallback_order : float
        Order used when the differences change sign (no observed order), > 0.
    order_range : (float, float)
        Observed orders outside it are clamped into it.

    Returns
    -------
    p : float
        Observed order (NaN when the differences change sign or one is zero).
    f_inf : float
        Extrapolated value with the order used (``p`` if usable, else clamped or fallback).
    assumed : bool
        True when the order used is not ``p`` itself.
    """
    r1, r2 = _ratio_pair(r)
    fb = _check_fallback(fallback_order)
    lo, hi = (float(v) for v in order_range)
    if not (0 < lo <= hi):
        raise ValueError(f"order_range={order_range!r} must satisfy 0 < low <= high")
    _check_finite(f_coarse, f_mid, f_fine)
    p, pe, _, f_inf = _extrapolate(f_coarse, f_mid, f_fine, r1, r2, fb, lo, hi)
    return p, f_inf, not (pe == p)


def _check_fallback(fallback_order) -> float:
    fb = float(fallback_order)
    if not (math.isfinite(fb) and fb > 0):
        raise ValueError(f"fallback_order={fb!r} must be finite and > 0")
    return fb


def _check_finite(*values) -> None:
    bad = [float(v) for v in values if not math.isfinite(float(v))]
    if bad:
        raise ValueError(f"the levels' values must be finite, got {bad[0]!r}")


def _extrapolate(f1, f2, f3, r1, r2, fb, lo, hi):
    """(observed p, order used, behaviour, f∞) of three levels coarse to fine."""
    e1, e2 = f1 - f2, f2 - f3
    if e1 == 0 or e2 == 0:
        p, pe, behaviour = float("nan"), fb, "flat"
    elif e1 / e2 < 0:
        p, pe, behaviour = float("nan"), fb, "oscillating"
    else:
        p = _observed_order(e1, e2, r1, r2)
        pe = min(max(p, lo), hi)
        # by the order, not by |e2| < |e1|: with unequal ratios a converging sequence
        # (p > 0) can have e1 / e2 < 1 (it needs only e1 / e2 > ln r1 / ln r2)
        behaviour = "converging" if p > 0 else "diverging"
    return p, pe, behaviour, f3 + (f3 - f2) / (r2**pe - 1.0)


def analyse_levels(
    levels: Sequence[ConvergenceLevel], fallback_order: float = 2.0, ratios=None
) -> ConvergenceStudy:
    """Observed order, extrapolation and per-level estimates from solved levels.

    Uses the three finest levels (the last three, ordered coarse to fine) and their effective
    refinement ratios ``(N_k+1 / N_k)^(1/3)`` from the cell counts, or ``ratios`` (r1, r2)
    when given (a refinement of part of the mesh, whose cell counts do not grow as h⁻³); the
    other fields of each level are kept, ``error_estimate`` and ``gci`` recomputed.
    """
    lv = list(levels)
    if len(lv) < 3:
        raise ValueError(f"need at least 3 levels, got {len(lv)}")
    c = [int(x.n_cells) for x in lv[-3:]]
    if not (0 < c[0] < c[1] < c[2]):
        raise ValueError(f"the last three levels must be finer and finer, got cells {c}")
    if ratios is None:
        ratios = ((c[1] / c[0]) ** (1 / 3), (c[2] / c[1]) ** (1 / 3))
    r1, r2 = _ratio_pair(ratios)
    f1, f2, f3 = (float(x.drag) for x in lv[-3:])
    _check_finite(f1, f2, f3)
    fb = _check_fallback(fallback_order)
    p, pe, behaviour, f_inf = _extrapolate(f1, f2, f3, r1, r2, fb, *ORDER_RANGE)
    assumed = not (pe == p)
    fs = SAFETY_ASSUMED if assumed else SAFETY_OBSERVED
    out = []
    for x in lv:
        flat = behaviour == "flat"  # a tie estimates nothing (it would claim zero error)
        err = abs(x.drag - f_inf) / abs(f_inf) if f_inf != 0 and not flat else float("nan")
        d = {k: getattr(x, k) for k in x.__dataclass_fields__}
        d.update(error_estimate=err, gci=fs * err)
        out.append(ConvergenceLevel(**d))
    return ConvergenceStudy(tuple(out), p, f_inf, assumed, pe, (r1, r2), behaviour, fs)


def convergence_study(
    cell: UnitCell,
    base: MeshParams | str = "production",
    levels: int = 3,
    ratio: float = 1.3,
    coarsest: float = 1.69,
    params: StokesParams | None = None,
    progress=None,
    refine: str = "all",
) -> ConvergenceStudy:
    """Solve ``cell`` on successively refined meshes (sizes × coarsest / ratioᵏ).

    Parameters
    ----------
    cell : UnitCell
        A cell with a small sphere.
    base : MeshParams or str
        Settings whose ``scale`` is varied (or a name of ``RESOLUTIONS``).
    levels : int
        Number of levels (≥ 3).
    ratio : float
        Nominal refinement ratio between levels (> 1); the estimate uses the effective
        ratios of the meshes (:func:`analyse_levels`).
    coarsest : float
        Scale of the coarsest level relative to ``base`` (> 0).
    params : StokesParams, optional
        Solver settings (ΔP ≠ 0: the drag is normalised by it).
    progress : callable, optional
        Called with each finished :class:`ConvergenceLevel`.
    refine : {"all", "skeleton"}
        ``"all"``: the whole size field (``MeshParams.scale``; geometrically similar meshes,
        effective ratios from the cell counts). ``"skeleton"``: only the element size on the
        large spheres (``h_large``, the levels' ``scale`` field then holds its factor; the
        nominal ratios are used), everything else as ``base``: the skeleton's part of the
        error, which can cancel against the small sphere's between similar levels
        (``benchmarks/skeleton_resolution.py``). Not quite alone: the small sphere's size is
        ``min(d / small_n, h_large)`` (and the gap sizes follow ``h_large``), so a sphere with
        ``d > small_n · h_large · factor`` is refined too.
    """
    from . import solve

    if refine not in ("all", "skeleton"):
        raise ValueError(f"refine={refine!r} must be 'all' or 'skeleton'")
    if cell.small is None:
        raise ValueError("a convergence study needs a cell with a small sphere")
    if isinstance(levels, bool) or not isinstance(levels, numbers.Integral) or levels < 3:
        raise ValueError(f"levels={levels!r} must be an integer >= 3")
    if not (isinstance(ratio, numbers.Real) and math.isfinite(ratio) and ratio > 1):
        raise ValueError(f"ratio={ratio!r} must be finite and > 1")
    if not (isinstance(coarsest, numbers.Real) and math.isfinite(coarsest) and coarsest > 0):
        raise ValueError(f"coarsest={coarsest!r} must be finite and > 0")
    if isinstance(base, str):
        if base not in RESOLUTIONS:
            raise ValueError(f"base={base!r} is not one of {tuple(RESOLUTIONS)}")
        base = RESOLUTIONS[base]
    params = params or StokesParams()
    if params.dp == 0:
        raise ValueError("params.dp=0: the normalised drag F_y / (ΔP L²) needs ΔP != 0 Pa")
    rows = []
    for k in range(int(levels)):
        f = coarsest / ratio**k
        if refine == "all":
            mp = base.refined(f)
        else:
            mp = replace(base, h_large=base.h_large * f)
        res = solve(cell, mp, params)
        lv = ConvergenceLevel(
            scale=mp.scale if refine == "all" else f,
            n_cells=res.mesh.n_cells,
            n_dofs=res.n_dofs,
            drag=res.small_drag_normalized,
            drag_surface=res.small_drag_surface_normalized,
            balance_error=res.balance_error,
            error_estimate=float("nan"),
            wall_time_s=res.timings.total,
        )
        rows.append(lv)
        log.info(
            "level %d: factor %.3f (%s), %d dofs, drag %.6e", k, f, refine, res.n_dofs, lv.drag
        )
        if progress:
            progress(lv)
    return analyse_levels(rows, ratios=None if refine == "all" else (ratio, ratio))
