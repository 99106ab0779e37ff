"""Stokes flow in unit cells (dolfinx, Taylor–Hood P2/P1) and the drag on every sphere."""

from ._conventions import force_from_residual, stress, traction_on_solid
from ._convergence import (
    ORDER_RANGE,
    ConvergenceLevel,
    ConvergenceStudy,
    analyse_levels,
    convergence_study,
    richardson,
)
from ._results import MODES, SolverInfo, SphereForce, StokesParams, StokesResult, Timings
from ._solver import solve, solve_mesh

__all__ = [
    "ORDER_RANGE",
    "ConvergenceLevel",
    "ConvergenceStudy",
    "analyse_levels",
    "convergence_study",
    "richardson",
    "MODES",
    "SolverInfo",
    "SphereForce",
    "StokesParams",
    "StokesResult",
    "Timings",
    "force_from_residual",
    "solve",
    "solve_mesh",
    "stress",
    "traction_on_solid",
]
