"""Mesh-convergence study of the small-sphere drag: observed order and Richardson estimate."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from dragnet.unitcells import RESOLUTIONS, MeshParams, UnitCell

from ._results import StokesParams

__all__ = ["ConvergenceLevel", "ConvergenceStudy", "convergence_study", "richardson"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConvergenceLevel:
    """One mesh level of a study.

    Attributes
    ----------
    scale : float
        Mesh-size factor (``MeshParams.scale``), proportional to h.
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
    """

    scale: float
    n_cells: int
    n_dofs: int
    drag: float
    drag_surface: float
    balance_error: float
    error_estimate: float
    wall_time_s: float


@dataclass(frozen=True)
class ConvergenceStudy:
    """Result of :func:`convergence_study`.

    Attributes
    ----------
    levels : tuple of ConvergenceLevel
        Coarse to fine.
    order : float
        Observed order p from the three finest levels (NaN if not monotone).
    extrapolated : float
        Richardson-extrapolated normalised drag.
    assumed_order : bool
        True when the observed order was unusable and ``fallback_order`` was used.
    """

    levels: tuple[ConvergenceLevel, ...]
    order: float
    extrapolated: float
    assumed_order: bool


def richardson(f_coarse: float, f_mid: float, f_fine: float, r: float, fallback_order=2.0):
    """Observed order and Richardson extrapolation from three levels with ratio ``r``.

    p = ln((f₁ − f₂)/(f₂ − f₃)) / ln r,  f∞ = f₃ + (f₃ − f₂)/(rᵖ − 1)   (Roache 1997)

    Returns ``(p, f_inf, assumed)``; when the differences change sign or p is outside
    [0.5, 6], ``fallback_order`` is used for the extrapolation and ``assumed`` is True.
    """
    d1, d2 = f_coarse - f_mid, f_mid - f_fine
    p = float("nan")
    if d1 != 0 and d2 != 0 and d1 / d2 > 0:
        p = math.log(d1 / d2) / math.log(r)
    assumed = not (0.5 <= p <= 6.0)
    pe = fallback_order if assumed else p
    return p, f_fine + (f_fine - f_mid) / (r**pe - 1), assumed


def convergence_study(
    cell: UnitCell,
    base: MeshParams | str = "production",
    levels: int = 3,
    ratio: float = 1.3,
    coarsest: float = 1.69,
    params: StokesParams | None = None,
    progress=None,
) -> ConvergenceStudy:
    """Solve ``cell`` on successively refined meshes (sizes × coarsest / ratioᵏ).

    Parameters
    ----------
    cell : UnitCell
        A cell with a small sphere.
    base : MeshParams or str
        Settings whose ``scale`` is varied.
    levels : int
        Number of levels (≥ 3).
    ratio : float
        Refinement ratio between levels (> 1).
    coarsest : float
        Scale of the coarsest level relative to ``base``.
    params : StokesParams, optional
        Solver settings.
    progress : callable, optional
        Called with each finished :class:`ConvergenceLevel`.
    """
    from . import solve

    if cell.small is None:
        raise ValueError("a convergence study needs a cell with a small sphere")
    if levels < 3:
        raise ValueError(f"levels={levels!r} must be >= 3")
    if not ratio > 1:
        raise ValueError(f"ratio={ratio!r} must be > 1")
    base = RESOLUTIONS[base] if isinstance(base, str) else base
    rows = []
    for k in range(levels):
        mp = base.refined(coarsest / ratio**k)
        res = solve(cell, mp, params)
        rows.append(
            dict(
                scale=mp.scale,
                n_cells=res.mesh.n_cells,
                n_dofs=res.n_dofs,
                drag=res.small_drag_normalized,
                drag_surface=res.small_drag_surface_normalized,
                balance_error=res.balance_error,
                wall_time_s=res.timings.total,
            )
        )
        log.info(
            "level %d: scale %.3f, %d dofs, drag %.6e", k, mp.scale, res.n_dofs, rows[-1]["drag"]
        )
        if progress:
            progress(ConvergenceLevel(**rows[-1], error_estimate=float("nan")))
    f = [r["drag"] for r in rows]
    p, f_inf, assumed = richardson(f[-3], f[-2], f[-1], ratio)
    out = tuple(
        ConvergenceLevel(**r, error_estimate=abs(r["drag"] - f_inf) / abs(f_inf)) for r in rows
    )
    return ConvergenceStudy(out, p, f_inf, assumed)
