r"""Steady 1-D Darcy flow along a column, solved with dolfinx (eqs. 3.6 and 4.7 of the thesis).

.. math:: \frac{d}{dz}\Big(K(z) \frac{dh}{dz}\Big) = 0,\qquad h(z_0) = h_b,\quad h(z_M) = h_t

on the interval :math:`[z_0, z_M]` cut into the DEM cells ``z_edges``, with a piecewise-constant
(DG0) conductivity K per cell and a continuous P1 head. Each DEM cell is split into ``refine``
finite elements, so every cell boundary is a mesh node; for a piecewise-constant K the exact
head is piecewise linear with kinks at the cell boundaries, and the P1 solution is then exact
(to round-off) at the nodes: :func:`layered_column_head` (resistances in series) checks it.

Conventions: z is the elevation (up), ``h = P / γ_w + z`` the hydraulic head, ``P`` the water
pressure with datum ``z = 0``. The Darcy velocity is ``v = −K dh/dz`` (up positive; a head
higher at the top drives a downward flow, v < 0). The drag-driving gradient of the coarse-grid
method (eq. 4.3–4.4, eq. 5.9) is ``∂P/∂z + γ_w = γ_w dh/dz``: the drag on a cell's solid is
``−γ_w (dh/dz) V_cell`` along z.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np

from dragnet.cgm import GAMMA_W

__all__ = ["DarcyColumn", "DarcySolution", "layered_column_head", "solve_darcy_column"]


def _check_edges(z_edges) -> np.ndarray:
    edges = np.asarray(z_edges, dtype=float)
    if edges.ndim != 1 or len(edges) < 2 or np.any(~(np.diff(edges) > 0)):
        raise ValueError(
            f"z_edges must be a 1-D increasing array of at least two elevations [m], got {edges}"
        )
    return edges


def _check_head(name: str, value) -> float:
    """A head in metres: a finite real number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not math.isfinite(v):
        raise ValueError(f"{name} = {value!r} must be a finite head in m")
    return v


def _check_conductivity(conductivity, m: int) -> np.ndarray:
    k = np.broadcast_to(np.asarray(conductivity, dtype=float), (m,)).copy()
    if np.any(~np.isfinite(k)) or np.any(k <= 0):
        raise ValueError(f"conductivity must be finite and > 0 m/s in every cell, got {k!r}")
    return k


def layered_column_head(z_edges, conductivity, head_bottom: float, head_top: float) -> np.ndarray:
    """Exact head at the cell boundaries of a layered column (resistances ``Δz/K`` in series).

    Parameters
    ----------
    z_edges : array_like, (M + 1,)
        Increasing cell boundaries [m].
    conductivity : array_like, (M,)
        Conductivity of each cell [m/s].
    head_bottom, head_top : float
        Heads imposed at ``z_edges[0]`` and ``z_edges[-1]`` [m].

    Returns
    -------
    ndarray, (M + 1,)
        Head at every boundary [m].
    """
    edges = _check_edges(z_edges)
    k = _check_conductivity(conductivity, len(edges) - 1)
    res = np.diff(edges) / k
    frac = np.concatenate([[0.0], np.cumsum(res)]) / np.sum(res)
    return head_bottom + (head_top - head_bottom) * frac


@dataclass(frozen=True)
class DarcySolution:
    """Head field of a column and the per-cell quantities the DEM needs.

    Attributes
    ----------
    z_edges : ndarray, (M + 1,)
        Cell boundaries [m].
    conductivity : ndarray, (M,)
        Conductivity used [m/s].
    head : ndarray, (M + 1,)
        Head at the cell boundaries [m] (P1 nodal values).
    z_nodes, head_nodes : ndarray
        Every finite-element node (sorted by z) and its head.
    gamma_w : float
        Unit weight of water [N/m³].
    """

    z_edges: np.ndarray
    conductivity: np.ndarray
    head: np.ndarray
    z_nodes: np.ndarray = field(repr=False)
    head_nodes: np.ndarray = field(repr=False)
    gamma_w: float = GAMMA_W

    @property
    def head_gradient(self) -> np.ndarray:
        """dh/dz in each cell (exact mean over the cell) [-]."""
        return np.diff(self.head) / np.diff(self.z_edges)

    @property
    def darcy_velocity(self) -> np.ndarray:
        """Darcy velocity v = −K dh/dz in each cell [m/s] (up positive)."""
        return -self.conductivity * self.head_gradient

    @property
    def driving_gradient(self) -> np.ndarray:
        """Drag-driving gradient ∂P/∂z + γ_w = γ_w dh/dz in each cell [Pa/m]."""
        return self.gamma_w * self.head_gradient

    @property
    def pressure_gradient(self) -> np.ndarray:
        """Pressure gradient ∂P/∂z = γ_w (dh/dz − 1) in each cell [Pa/m]."""
        return self.gamma_w * (self.head_gradient - 1.0)

    @property
    def pressure(self) -> np.ndarray:
        """Water pressure P = γ_w (h − z) at the cell boundaries [Pa] (datum z = 0)."""
        return self.gamma_w * (self.head - self.z_edges)


class DarcyColumn:
    """Reusable dolfinx solver of the 1-D Darcy problem on a fixed column.

    The mesh, spaces, forms and boundary conditions are built (and JIT-compiled) once;
    :meth:`solve` only copies the cell conductivities into the DG0 function and solves, so it
    can run every few DEM steps.

    Parameters
    ----------
    z_edges : array_like, (M + 1,)
        Increasing DEM cell boundaries [m]; the domain is ``[z_edges[0], z_edges[-1]]``.
    head_bottom, head_top : float
        Heads imposed at the bottom and the top [m].
    refine : int
        Finite elements per DEM cell (1 is exact for piecewise-constant K).
    gamma_w : float
        Unit weight of water [N/m³].
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_SELF``: the problem is tiny and every DEM process solves its own.
    """

    def __init__(
        self,
        z_edges,
        head_bottom: float,
        head_top: float,
        *,
        refine: int = 1,
        gamma_w: float = GAMMA_W,
        comm=None,
    ):
        import ufl
        from dolfinx import fem, mesh
        from dolfinx.fem.petsc import LinearProblem
        from mpi4py import MPI
        from petsc4py import PETSc

        from dragnet._compat import geometry_dofmap, scalar_space

        self.z_edges = _check_edges(z_edges)
        if isinstance(refine, bool) or not isinstance(refine, numbers.Integral) or refine < 1:
            raise ValueError(f"refine must be an integer >= 1 (elements per cell), got {refine!r}")
        self.refine = int(refine)
        self.gamma_w = float(gamma_w)
        m = len(self.z_edges) - 1
        nfe = m * self.refine
        z0, z1 = float(self.z_edges[0]), float(self.z_edges[-1])
        # nodes: each DEM cell split uniformly into `refine` elements
        t = np.linspace(0.0, 1.0, self.refine + 1)[:-1]
        znodes = np.concatenate(
            [a + (b - a) * t for a, b in zip(self.z_edges[:-1], self.z_edges[1:], strict=True)]
            + [[z1]]
        )
        comm = MPI.COMM_SELF if comm is None else comm
        self._mesh = msh = mesh.create_interval(comm, nfe, [0.0, float(nfe)])
        x = msh.geometry.x
        idx = np.rint(x[:, 0]).astype(int)
        x[:, 0] = znodes[idx]
        # DG0 conductivity: DEM cell of each finite element from its midpoint
        self._V0 = V0 = scalar_space(msh, 0, "DG")
        gdm = geometry_dofmap(msh)
        mid = x[gdm, 0].mean(axis=1)
        self._cell_of_element = np.clip(np.searchsorted(self.z_edges, mid) - 1, 0, m - 1)
        ncells = msh.topology.index_map(1).size_local
        self._dg0_dofs = np.array([V0.dofmap.cell_dofs(c)[0] for c in range(ncells)], dtype=int)
        self._K = fem.Function(V0)
        self._V = V = scalar_space(msh, 1)
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        a = self._K * ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx
        zero = fem.Constant(msh, PETSc.ScalarType(0.0))
        rhs = zero * v * ufl.dx
        tol = 1e-9 * (z1 - z0)
        bot = fem.locate_dofs_geometrical(V, lambda p: np.abs(p[0] - z0) < tol)
        top = fem.locate_dofs_geometrical(V, lambda p: np.abs(p[0] - z1) < tol)
        self._hb = fem.Constant(msh, PETSc.ScalarType(_check_head("head_bottom", head_bottom)))
        self._ht = fem.Constant(msh, PETSc.ScalarType(_check_head("head_top", head_top)))
        bcs = [fem.dirichletbc(self._hb, bot, V), fem.dirichletbc(self._ht, top, V)]
        self._problem = LinearProblem(
            a, rhs, bcs=bcs, petsc_options={"ksp_type": "preonly", "pc_type": "lu"}
        )
        zd = V.tabulate_dof_coordinates()[:, 0]
        self._order = np.argsort(zd, kind="stable")
        self._z_nodes = zd[self._order]
        self._edge_nodes = np.searchsorted(self._z_nodes, self.z_edges - tol)

    @property
    def head_bottom(self) -> float:
        """Head imposed at the bottom [m]."""
        return float(self._hb.value)

    @head_bottom.setter
    def head_bottom(self, value: float) -> None:
        self._hb.value = _check_head("head_bottom", value)

    @property
    def head_top(self) -> float:
        """Head imposed at the top [m]."""
        return float(self._ht.value)

    @head_top.setter
    def head_top(self, value: float) -> None:
        self._ht.value = _check_head("head_top", value)

    def solve(self, conductivity) -> DarcySolution:
        """Solve for the head with the given conductivity per DEM cell [m/s]."""
        k = _check_conductivity(conductivity, len(self.z_edges) - 1)
        self._K.x.array[self._dg0_dofs] = k[self._cell_of_element]
        uh = self._problem.solve()
        h = np.asarray(uh.x.array, dtype=float)[self._order].copy()
        return DarcySolution(
            z_edges=self.z_edges.copy(),
            conductivity=k,
            head=h[self._edge_nodes],
            z_nodes=self._z_nodes.copy(),
            head_nodes=h,
            gamma_w=self.gamma_w,
        )


def solve_darcy_column(
    z_edges, conductivity, head_bottom: float, head_top: float, *, refine: int = 1, **kw
) -> DarcySolution:
    """One-off :class:`DarcyColumn` solve (see there for the parameters)."""
    return DarcyColumn(z_edges, head_bottom, head_top, refine=refine, **kw).solve(conductivity)
