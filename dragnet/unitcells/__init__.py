"""Unit cells of touching spheres with one small sphere: geometry, rules, grid and meshes.

The geometry (:class:`UnitCell`) is pure numpy; :func:`build` and :func:`generate_mesh` need
gmsh, :func:`to_dolfinx` needs dolfinx. Both are imported only when called.
"""

from ._cell import (
    CONTACT_TREATMENTS,
    FACES,
    PACKINGS,
    CellParams,
    LargeSphere,
    Neck,
    PlacementError,
    SmallSphere,
    UnitCell,
    skeleton_porosity,
    touching_radius,
)
from ._gmsh import (
    RESOLUTIONS,
    CellTags,
    MeshParams,
    MeshStats,
    build,
    generate_mesh,
    gmsh_session,
    set_size_field,
)
from ._grid import TABLE51, GridCase, case_id, grid_axes, table51_cases, table51_counts
from ._mesh import CellMesh, mesh_cell, write_msh

__all__ = [
    "RESOLUTIONS",
    "CellMesh",
    "CellTags",
    "MeshParams",
    "MeshStats",
    "build",
    "generate_mesh",
    "gmsh_session",
    "mesh_cell",
    "set_size_field",
    "write_msh",
    "CONTACT_TREATMENTS",
    "FACES",
    "PACKINGS",
    "TABLE51",
    "CellParams",
    "GridCase",
    "LargeSphere",
    "Neck",
    "PlacementError",
    "SmallSphere",
    "UnitCell",
    "case_id",
    "grid_axes",
    "skeleton_porosity",
    "table51_cases",
    "table51_counts",
    "touching_radius",
]
