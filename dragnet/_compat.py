"""Every difference between the Debian 12 and Debian 13 stacks, in one place.

| | Debian 12 | Debian 13 |
|---|---|---|
| dolfinx / dolfinx_mpc | 0.5.2 / 0.5.0 | 0.9.0 / 0.9.1 |
| gmsh | 4.8.4 | 4.13.1 |
| numpy | 1.24 | 2.2 |
| torch | 1.13 | 2.6 |

(Debian package versions; Debian 12's gmsh 4.8.4 reports ``gmsh.__version__ == "4.8.0"``.)

Science code imports helpers from here instead of testing versions itself. Heavy modules are
imported inside the functions, so importing this module is cheap.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import sys
from functools import lru_cache

import numpy as np

__all__ = [
    "dolfinx_version",
    "gmsh_version",
    "versions",
    "vector_space",
    "scalar_space",
    "petsc_vec",
    "model_to_mesh",
    "write_meshtags",
    "geometry_dofmap",
    "trapezoid",
    "jacrev_vmap",
    "mpc_backsubstitution",
    "eval_points",
    "mpi4py_futures_shared_pool",
    "form_kwargs",
]

#: numpy 2 renamed trapz to trapezoid (trapz warns, then goes away)
trapezoid = getattr(np, "trapezoid", None) or np.trapz  # noqa: NPY201 - numpy 1.24


def _version_tuple(s: str) -> tuple[int, ...]:
    out = []
    for part in s.split(".")[:3]:
        digits = "".join(ch for ch in part if ch.isdigit())
        out.append(int(digits) if digits else 0)
    return tuple(out)


@lru_cache(maxsize=1)
def dolfinx_version() -> tuple[int, ...]:
    """Dolfinx version as a tuple, e.g. (0, 5, 2)."""
    import dolfinx

    return _version_tuple(dolfinx.__version__)


@lru_cache(maxsize=1)
def gmsh_version() -> tuple[int, ...]:
    """Gmsh version as a tuple."""
    import gmsh

    return _version_tuple(gmsh.__version__)


def versions() -> dict[str, str]:
    """Versions of the numerical stack that are importable (provenance of every result)."""
    out = {}
    for mod in ("numpy", "scipy", "dolfinx", "gmsh", "petsc4py", "mpi4py", "torch"):
        if mod == "torch" and mod not in sys.modules:
            # importing torch costs ~1 s per solve process: read its installed metadata (the
            # public version, as torch.__version__ gives it for Debian's build)
            try:
                out[mod] = importlib.metadata.version(mod).split("+")[0]
            except Exception:  # noqa: BLE001 - not installed
                pass
            continue
        try:
            m = importlib.import_module(mod)
            out[mod] = str(getattr(m, "__version__", "?"))
        except Exception:  # noqa: BLE001 - a missing optional module is recorded, not fatal
            continue
    try:
        from petsc4py import PETSc

        out["petsc"] = ".".join(map(str, PETSc.Sys.getVersion()))
    except Exception:  # noqa: BLE001
        pass
    try:
        out["dolfinx_mpc"] = importlib.metadata.version("dolfinx_mpc")
    except Exception:  # noqa: BLE001
        pass
    import dragnet

    out["dragnet"] = dragnet.__version__
    return out


def vector_space(mesh, degree: int):
    """Continuous Lagrange vector space (0.9: ``functionspace``; 0.5: ``VectorFunctionSpace``)."""
    from dolfinx import fem

    if hasattr(fem, "functionspace"):
        return fem.functionspace(mesh, ("Lagrange", degree, (mesh.geometry.dim,)))
    return fem.VectorFunctionSpace(mesh, ("Lagrange", degree))


def scalar_space(mesh, degree: int, family: str = "Lagrange"):
    """Scalar space of ``family`` and ``degree``."""
    from dolfinx import fem

    if hasattr(fem, "functionspace"):
        return fem.functionspace(mesh, (family, degree))
    return fem.FunctionSpace(mesh, (family, degree))


def petsc_vec(u):
    """The PETSc Vec of a dolfinx Function (0.9: ``u.x.petsc_vec``; 0.5: ``u.vector``)."""
    return u.x.petsc_vec if hasattr(u.x, "petsc_vec") else u.vector


def model_to_mesh(model, comm, rank: int = 0, gdim: int = 3):
    """Gmsh model -> (mesh, cell_tags, facet_tags); a 3-tuple in both 0.5 and 0.9."""
    from dolfinx.io import gmshio

    out = gmshio.model_to_mesh(model, comm, rank, gdim=gdim)
    if hasattr(out, "mesh"):  # dolfinx >= 0.10 returns a MeshData
        return out.mesh, out.cell_tags, out.facet_tags
    return out


def write_meshtags(xdmf, tags, mesh) -> None:
    """XDMFFile.write_meshtags: 0.9 also wants the geometry."""
    if dolfinx_version() >= (0, 8):
        xdmf.write_meshtags(tags, mesh.geometry)
    else:
        xdmf.write_meshtags(tags)


def geometry_dofmap(mesh) -> np.ndarray:
    """Geometry dofmap as a (num_cells, nodes_per_cell) array in both versions."""
    dm = mesh.geometry.dofmap
    if isinstance(dm, np.ndarray):
        return dm
    n = dm.num_nodes
    return dm.array.reshape(n, -1)


def eval_points(u, points: np.ndarray) -> np.ndarray:
    """Values of Function ``u`` at ``points`` (N, 3) owned by this rank; NaN where not found."""
    from dolfinx import geometry

    msh = u.function_space.mesh
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if hasattr(geometry, "bb_tree"):  # dolfinx >= 0.7
        tree = geometry.bb_tree(msh, msh.topology.dim)
        cand = geometry.compute_collisions_points(tree, pts)
    else:
        tree = geometry.BoundingBoxTree(msh, msh.topology.dim)
        cand = geometry.compute_collisions(tree, pts)
    cells = geometry.compute_colliding_cells(msh, cand, pts)
    vs = u.function_space.dofmap.index_map_bs
    out = np.full((len(pts), vs), np.nan)
    first = np.full(len(pts), -1, dtype=np.int32)
    for i in range(len(pts)):
        c = cells.links(i)
        if len(c):
            first[i] = c[0]
    found = first >= 0
    if found.any():  # one batched eval: the per-point call costs ~50 us
        out[found] = np.asarray(u.eval(pts[found], first[found])).reshape(-1, vs)
    return out


def mpi4py_futures_shared_pool() -> bool | None:
    """Whether this process runs under ``python -m mpi4py.futures`` (None if unknown).

    mpi4py keeps that pool in a private module: ``futures._lib`` (3.1, Debian 12) or
    ``futures._core`` (4.0, Debian 13).
    """
    import importlib

    for name in ("mpi4py.futures._core", "mpi4py.futures._lib"):
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        if hasattr(mod, "SharedPool"):
            return mod.SharedPool is not None
    return None


def mpc_backsubstitution(mpc, u) -> None:
    """Set slave values of ``u`` from its masters (0.5 wants the PETSc Vec)."""
    mpc.backsubstitution(petsc_vec(u))


def form_kwargs(**kw) -> dict:
    """Rename jit/form-compiler keyword arguments for this dolfinx."""
    if dolfinx_version() >= (0, 6):
        ren = {"form_compiler_params": "form_compiler_options", "jit_params": "jit_options"}
    else:
        ren = {"form_compiler_options": "form_compiler_params", "jit_options": "jit_params"}
    return {ren.get(k, k): v for k, v in kw.items()}


def jacrev_vmap():
    """(jacrev, vmap) from ``torch.func`` (torch >= 2) or ``functorch`` (torch 1.13)."""
    try:
        from torch.func import jacrev, vmap
    except ImportError:  # torch 1.13
        from functorch import jacrev, vmap
    return jacrev, vmap
