"""The undisturbed skeleton flow of a packing, sampled on a regular grid of its unit cell.

One skeleton-only Stokes solve per packing (``cell`` mode, no small sphere) gives the velocity
``u`` and, through the momentum equation ``mu lap(u) = grad(p)`` that holds in the pore space,
its Laplacian from the L2-projected pressure gradient (smoother than second derivatives of the
P2 velocity). Both are stored scaled by the driving pressure, ``u_hat = u mu / dP`` [m] and
``lap_hat = lap(u) mu / dP = grad(p) / dP`` [1/m], so that the field holds for any viscosity and
pressure drop (Stokes flow is linear). Grid nodes inside the solid carry zero (no-slip
continuation of the velocity; the Laplacian there is set to zero, which only affects centres
within one grid spacing of a wall).
"""

from __future__ import annotations

import json
import logging
import os
import time
import zipfile
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

__all__ = ["SkeletonField", "compute_skeleton_field", "load_field", "FIELD_DIR"]

log = logging.getLogger(__name__)

#: Folder of the shipped fields ``<packing>.npz``.
FIELD_DIR = Path(__file__).parent / "data"
#: File format version of the field files.
FORMAT_VERSION = 1


@dataclass(frozen=True)
class SkeletonField:
    """The skeleton flow of one packing on an ``n^3`` grid of ``[0, L]^3``.

    Attributes
    ----------
    packing : str
        SC, BCC or FCC.
    L : float
        Cell side [m].
    u_hat : ndarray, shape (n, n, n, 3)
        Velocity times ``mu / dP`` [m] at the grid nodes (``u_hat[i, j, k]`` at
        ``(i, j, k) * L / (n - 1)``); flow along +y.
    lap_hat : ndarray, shape (n, n, n, 3)
        Laplacian of the velocity times ``mu / dP`` [1/m].
    fluid : ndarray of bool, shape (n, n, n)
        Whether the node lies in the meshed pore space.
    provenance : dict
        Mesh statistics, balance error, resolution, versions.
    """

    packing: str
    L: float
    u_hat: np.ndarray = field(repr=False)
    lap_hat: np.ndarray = field(repr=False)
    fluid: np.ndarray = field(repr=False)
    provenance: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        # shared through load_field's cache: a caller writing into it would change every
        # later faxen_drag
        for name in ("u_hat", "lap_hat", "fluid"):
            a = np.array(getattr(self, name), copy=True)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n(self) -> int:
        """Grid nodes per direction."""
        return self.u_hat.shape[0]

    def save(self, path: str | os.PathLike) -> None:
        """Write the field atomically (``.npz``, float32 values)."""
        path = Path(path)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}")
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                format_version=np.int64(FORMAT_VERSION),
                packing=np.str_(self.packing),
                L=np.float64(self.L),
                u_hat=self.u_hat.astype(np.float32),
                lap_hat=self.lap_hat.astype(np.float32),
                fluid=self.fluid,
                provenance=np.str_(json.dumps(self.provenance, sort_keys=True)),
            )
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> SkeletonField:
        """Read a field written by :meth:`save`; a wrong or corrupt file raises ValueError."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                version = int(z["format_version"])
                if version != FORMAT_VERSION:
                    raise ValueError(f"format version {version}, expected {FORMAT_VERSION}")
                out = cls(
                    packing=str(z["packing"]),
                    L=float(z["L"]),
                    u_hat=z["u_hat"].astype(np.float64),
                    lap_hat=z["lap_hat"].astype(np.float64),
                    fluid=z["fluid"].astype(bool),
                    provenance=json.loads(str(z["provenance"])),
                )
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as err:
            raise ValueError(f"{path}: not a readable skeleton field file ({err})") from err
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from err
        n = out.u_hat.shape[0]
        if (
            out.u_hat.shape != (n, n, n, 3)
            or out.lap_hat.shape != out.u_hat.shape
            or out.fluid.shape != (n, n, n)
        ):
            raise ValueError(
                f"{path}: field arrays have shapes {out.u_hat.shape}, {out.lap_hat.shape}, "
                f"{out.fluid.shape}, expected (n, n, n, 3) twice and (n, n, n)"
            )
        return out

    def symmetrized(self) -> SkeletonField:
        """The field averaged over the 16 symmetries of the cell problem.

        The exact skeleton flow has them all: the mirrors ``x -> L - x`` and ``z -> L - z``
        (the normal component changes sign), the swap ``x <-> z`` (components swapped) and the
        mirror ``y -> L - y`` with the flow reversed (Stokes flow is reversible: ``u_y`` and
        ``grad p`` along y even, the transverse components odd). A mesh is not symmetric, so
        the sampled field is so only to the mesh error (the pressure gradient of a P1 pressure
        least: tens of % node to node); the average is a better estimate and gives every
        pair of image cells the same Faxén drag. Nodes are fluid only if all their images are.
        """
        fluid = np.logical_and.reduce(_images(self.fluid))
        u = np.mean(_images(self.u_hat), axis=0)
        lap = np.mean(_images(self.lap_hat), axis=0)
        u[~fluid] = 0.0
        lap[~fluid] = 0.0
        # how far the sample was from symmetric (median over the fluid nodes, relative to
        # the largest value): the mesh error the average removes
        prov = dict(
            self.provenance,
            symmetrized=True,
            asymmetry_u_y=asymmetry(self.u_hat[..., 1], fluid),
            asymmetry_lap_y=asymmetry(self.lap_hat[..., 1], fluid),
        )
        return SkeletonField(self.packing, self.L, u, lap, fluid, prov)

    @cached_property
    def _interpolator(self):
        """Trilinear interpolator of ``(u_hat, lap_hat)``, built once per field."""
        from scipy.interpolate import RegularGridInterpolator

        ax = np.linspace(0.0, self.L, self.n)
        both = np.concatenate([self.u_hat, self.lap_hat], axis=-1)
        return RegularGridInterpolator((ax, ax, ax), both)

    def interpolate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trilinear ``(u_hat, lap_hat)`` at ``points`` (N, 3) [m] in ``[0, L]^3``."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if np.any(pts < -1e-12 * self.L) or np.any(pts > self.L * (1 + 1e-12)):
            bad = pts[np.any((pts < 0) | (pts > self.L), axis=1)][0]
            raise ValueError(f"point {bad.tolist()} is outside the cell [0, {self.L}]^3")
        vals = self._interpolator(np.clip(pts, 0.0, self.L))
        return vals[:, :3], vals[:, 3:]


def _images(a: np.ndarray) -> list[np.ndarray]:
    """``a`` (n, n, n[, 3]) under the 16 maps ``Ry^r S^s Mz^b Mx^a`` of the cell problem.

    A vector field's components follow: Mx flips x, Mz flips z, the swap S exchanges x and
    z, and Ry (the y mirror with the flow reversed) flips x and z.
    """
    vec = a.ndim == 4

    def flip(v, comps):
        if not vec:
            return v
        sign = np.ones(3)
        sign[list(comps)] = -1.0
        return v * sign

    out = []
    for mx in (False, True):
        b = flip(a[::-1], [0]) if mx else a
        for mz in (False, True):
            c = flip(b[:, :, ::-1], [2]) if mz else b
            for sw in (False, True):
                e = c
                if sw:
                    e = np.swapaxes(c, 0, 2)
                    e = e[..., ::-1] if vec else e  # (x, y, z) components -> (z, y, x)
                for ry in (False, True):
                    out.append(flip(e[:, ::-1], [0, 2]) if ry else e)
    return out


def asymmetry(a: np.ndarray, fluid: np.ndarray) -> float:
    """Median over ``fluid`` nodes of ``max_g |g a - a|`` / ``max |a|`` for a y-component.

    ``a`` (n, n, n) is the flow-direction component of a field (even under all 16 maps).
    """
    dev = np.max([np.abs(im - a) for im in _images(a)], axis=0)
    return float(np.median(dev[fluid]) / np.abs(a[fluid]).max())


def compute_skeleton_field(
    packing: str, resolution="production", n: int = 41, comm=None, symmetrize: bool = True
) -> SkeletonField:
    """Solve the skeleton-only cell of ``packing`` and sample its flow on an ``n^3`` grid.

    Parameters
    ----------
    packing : str
        SC, BCC or FCC.
    resolution : str or MeshParams
        Mesh of the skeleton solve.
    n : int
        Grid nodes per direction (>= 2).
    comm : MPI communicator, optional
        Serial by default (the sampling gathers on rank 0).
    symmetrize : bool
        Average the sampled field over the cell's symmetries (:meth:`SkeletonField.symmetrized`).
    """
    import ufl
    from dolfinx.fem.petsc import LinearProblem
    from mpi4py import MPI

    from dragnet._compat import eval_points, vector_space
    from dragnet.stokes import StokesParams, solve_mesh
    from dragnet.unitcells import CellParams, UnitCell, mesh_cell

    if int(n) < 2:
        raise ValueError(f"n={n!r} must be >= 2")
    comm = comm or MPI.COMM_SELF
    t0 = time.perf_counter()
    cell = UnitCell(CellParams(packing))
    params = StokesParams()
    cm = mesh_cell(cell, resolution, comm=comm)
    res = solve_mesh(cm, params, t_mesh=time.perf_counter() - t0, keep_fields=True)
    uh, ph = res.fields
    # L2 projection of grad(p)/dP onto continuous P1 (mu lap u = grad p in the pore space)
    W = vector_space(cm.mesh, 1)
    g, v = ufl.TrialFunction(W), ufl.TestFunction(W)
    proj = LinearProblem(
        ufl.inner(g, v) * ufl.dx,
        ufl.inner(ufl.grad(ph) / params.dp, v) * ufl.dx,
        petsc_options={"ksp_type": "cg", "pc_type": "jacobi", "ksp_rtol": 1e-12},
    )
    lap = proj.solve()
    L = cell.L
    ax = np.linspace(0.0, L, int(n))
    pts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    u_vals = eval_points(uh, pts)
    g_vals = eval_points(lap, pts)
    if comm.size > 1:  # a point is found on one rank (NaN elsewhere)
        u_vals = np.nanmax(np.stack(comm.allgather(np.nan_to_num(u_vals, nan=-np.inf))), 0)
        g_vals = np.nanmax(np.stack(comm.allgather(np.nan_to_num(g_vals, nan=-np.inf))), 0)
        u_vals[np.isinf(u_vals)] = np.nan
        g_vals[np.isinf(g_vals)] = np.nan
    fluid = np.isfinite(u_vals).all(axis=1)
    u_vals[~fluid] = 0.0
    g_vals[~fluid] = 0.0
    shape = (int(n),) * 3
    prov = {
        "resolution": resolution if isinstance(resolution, str) else "custom",
        "mesh_params": res.mesh_params,
        "n_cells": res.mesh.n_cells,
        "n_dofs": res.n_dofs,
        "balance_error": res.balance_error,
        "balance_error_variational": res.balance_error_variational,
        "residual": res.solver.residual,
        "permeability": res.permeability,
        "versions": res.versions,
        "wall_time_s": time.perf_counter() - t0,
    }
    log.info("skeleton field %s: %d of %d nodes in the fluid", packing, fluid.sum(), fluid.size)
    out = SkeletonField(
        packing=cell.packing,
        L=L,
        u_hat=(u_vals * params.mu / params.dp).reshape(*shape, 3),
        lap_hat=g_vals.reshape(*shape, 3),  # already grad(p) / dP
        fluid=fluid.reshape(shape),
        provenance=prov,
    )
    return out.symmetrized() if symmetrize else out


@lru_cache(maxsize=8)
def load_field(packing: str) -> SkeletonField:
    """The shipped skeleton field of ``packing`` (cached)."""
    from dragnet.unitcells._cell import _check_packing

    p = _check_packing(packing)
    path = FIELD_DIR / f"{p}.npz"
    if not path.exists():
        raise FileNotFoundError(
            f"no shipped skeleton field for {p} ({path}); build it with "
            f"'python scripts/build_faxen_fields.py --packing {p}'"
        )
    return SkeletonField.load(path)
