"""Fluid-side providers for a DEM coupling loop: what the drag laws need at each particle.

A provider has ``local(positions) -> LocalFlow`` and, optionally, ``update(positions, radii)``
(called by the coupling with every sphere before the drag is computed):

- :class:`UniformFlow`: constant fields (falling sphere, a prescribed gradient);
- :class:`SeepageColumn`: the Darcy–DEM column of Chapters 3–4 of the thesis: per-cell porosity
  and specific surface from the spheres (exact slab cuts), Kozeny–Carman conductivity (eq. 4.8),
  steady 1-D Darcy flow with dolfinx (eq. 4.7), drag-driving gradient per cell.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from dragnet.cgm import MU_WATER, RHO_W, G, kozeny_carman_conductivity

from ._binning import ColumnBins, bin_spheres, cell_index
from ._darcy import DarcyColumn, DarcySolution

__all__ = ["LocalFlow", "SeepageColumn", "UniformFlow"]


@dataclass(frozen=True)
class LocalFlow:
    """Fluid fields at N particles.

    Attributes
    ----------
    driving_gradient : ndarray, (N, 3)
        ∇P − ρ_w g [Pa/m]: the gradient that drives the drag (zero in hydrostatic water).
    porosity : ndarray, (N,)
        Porosity of the particle's REV (NaN if unknown).
    specific_surface : ndarray, (N,)
        S_s of the particle's REV [m²/kg] (NaN if unknown).
    fluid_velocity : ndarray, (N, 3)
        Interstitial (pore) water velocity [m/s].
    rho_s : float
        Solid density used in ``specific_surface`` [kg/m³] (NaN if unknown).
    cell : ndarray of int, (N,) or None
        Column cell of each particle (-1 below, M above), if the provider has cells.
    """

    driving_gradient: np.ndarray
    porosity: np.ndarray
    specific_surface: np.ndarray
    fluid_velocity: np.ndarray
    rho_s: float = float("nan")
    cell: np.ndarray | None = None


class UniformFlow:
    """The same fluid fields at every particle.

    Parameters
    ----------
    driving_gradient : array_like, (3,)
        ∇P − ρ_w g [Pa/m]; 0 for still water.
    fluid_velocity : array_like, (3,)
        Water velocity [m/s] (for the Stokes law).
    porosity, specific_surface, rho_s : float, optional
        REV values for the CGM laws.
    """

    def __init__(
        self,
        driving_gradient=(0.0, 0.0, 0.0),
        fluid_velocity=(0.0, 0.0, 0.0),
        porosity: float = float("nan"),
        specific_surface: float = float("nan"),
        rho_s: float = float("nan"),
    ):
        self.driving_gradient = _vector3("driving_gradient", driving_gradient, "Pa/m")
        self.fluid_velocity = _vector3("fluid_velocity", fluid_velocity, "m/s")
        self.porosity = float(porosity)
        self.specific_surface = float(specific_surface)
        self.rho_s = float(rho_s)

    def local(self, positions) -> LocalFlow:
        """Fields at ``positions`` (N, 3)."""
        n = len(positions)
        return LocalFlow(
            driving_gradient=np.broadcast_to(self.driving_gradient, (n, 3)),
            porosity=np.full(n, self.porosity),
            specific_surface=np.full(n, self.specific_surface),
            fluid_velocity=np.broadcast_to(self.fluid_velocity, (n, 3)),
            rho_s=self.rho_s,
        )


def _vector3(name: str, value, unit: str) -> np.ndarray:
    """A finite 3-vector, or a ValueError naming ``name``."""
    a = np.asarray(value, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers in {unit}, got {value!r}")
    return a


class SeepageColumn:
    """Darcy–DEM column: binning, Kozeny–Carman conductivity and a dolfinx Darcy solve per update.

    The column axis is z (index ``axis`` of the positions), cells are the slabs between
    ``z_edges``; heads are imposed at the bottom and at the top (head higher at the top: downward
    seepage, as in the suffusion tests of Chapter 4).

    Parameters
    ----------
    z_edges : array_like, (M + 1,)
        Increasing cell boundaries [m].
    cross_section : float
        Column cross-section [m²] (lateral walls or periodic laterals).
    head_bottom, head_top : float
        Imposed heads [m] at ``z_edges[0]`` and ``z_edges[-1]``.
    rho_s : float
        Solid density [kg/m³].
    A : float, optional
        Kozeny–Carman factor of :func:`dragnet.cgm.kozeny_carman_conductivity` (its default if
        None).
    rho_w, mu, g : float
        Water density, viscosity and gravity.
    refine : int
        Finite elements per cell (1 is exact for piecewise-constant K).
    axis : int
        Index of the vertical coordinate.
    """

    def __init__(
        self,
        z_edges,
        cross_section: float,
        head_bottom: float,
        head_top: float,
        *,
        rho_s: float,
        A: float | None = None,
        rho_w: float = RHO_W,
        mu: float = MU_WATER,
        g: float = G,
        refine: int = 1,
        axis: int = 2,
    ):
        self.z_edges = np.asarray(z_edges, dtype=float)
        self.cross_section = float(cross_section)
        self.rho_s, self.A, self.rho_w, self.mu, self.g = float(rho_s), A, rho_w, mu, g
        self.axis = int(axis)

        def positive(v) -> bool:
            return isinstance(v, numbers.Real) and math.isfinite(v) and v > 0

        for name, value, ok, rule in (
            ("cross_section", cross_section, positive(self.cross_section), "> 0 m²"),
            ("rho_s", rho_s, positive(self.rho_s), "> 0 kg/m³"),
            ("rho_w", rho_w, positive(rho_w), "> 0 kg/m³"),
            ("mu", mu, positive(mu), "> 0 Pa·s"),
            ("g", g, positive(g), "> 0 m/s²"),
            ("A", A, A is None or positive(A), "> 0 (None: the default)"),
            ("axis", axis, self.axis in (0, 1, 2), "0, 1 or 2"),
        ):
            if not ok:
                raise ValueError(f"SeepageColumn: {name} = {value!r} must be {rule}")
        self.darcy = DarcyColumn(
            self.z_edges, head_bottom, head_top, refine=refine, gamma_w=rho_w * g
        )
        self.bins: ColumnBins | None = None
        self.conductivity: np.ndarray | None = None
        self.solution: DarcySolution | None = None
        self.n_updates = 0

    @property
    def n_cells(self) -> int:
        """Number of column cells M."""
        return len(self.z_edges) - 1

    def update(self, positions, radii) -> DarcySolution:
        """Bin the spheres, compute K per cell and solve the Darcy problem.

        Parameters
        ----------
        positions : array_like, (N, 3)
            Centres of every sphere of the column (skeleton and fines) [m].
        radii : array_like, (N,)
            Their radii [m].
        """
        z = np.asarray(positions, dtype=float)[:, self.axis]
        self.bins = bins = bin_spheres(self.z_edges, self.cross_section, z, radii, self.rho_s)
        n = bins.porosity
        if np.any(bins.solid_volume <= 0):
            raise ValueError(
                f"column cells {np.flatnonzero(bins.solid_volume <= 0).tolist()} hold no solid: "
                "Kozeny–Carman needs 0 < n < 1 in every cell"
            )
        self.conductivity = kozeny_carman_conductivity(
            n, bins.specific_surface, self.rho_s, A=self.A, rho_w=self.rho_w, mu=self.mu, g=self.g
        )
        self.solution = self.darcy.solve(self.conductivity)
        self.n_updates += 1
        return self.solution

    def local(self, positions) -> LocalFlow:
        """Per-particle fields from the last :meth:`update` (cell of the particle's centre).

        Particles outside the column get no driving gradient and no flow velocity; their
        porosity and specific surface are those of the nearest cell.
        """
        if self.solution is None or self.bins is None:
            raise RuntimeError("call update() before local()")
        pos = np.asarray(positions, dtype=float)
        cell = cell_index(self.z_edges, pos[:, self.axis])
        inside = (cell >= 0) & (cell < self.n_cells)
        c = np.clip(cell, 0, self.n_cells - 1)
        grad = np.zeros((len(pos), 3))
        grad[:, self.axis] = np.where(inside, self.solution.driving_gradient[c], 0.0)
        n = self.bins.porosity
        vel = np.zeros((len(pos), 3))
        vel[:, self.axis] = np.where(inside, self.solution.darcy_velocity[c] / n[c], 0.0)
        return LocalFlow(
            driving_gradient=grad,
            porosity=n[c],
            specific_surface=self.bins.specific_surface[c],
            fluid_velocity=vel,
            rho_s=self.rho_s,
            cell=cell,
        )
