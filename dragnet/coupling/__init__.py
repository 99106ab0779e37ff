"""Continuum side of the DEM coupling (issue 6): column binning, Kozeny–Carman, 1-D Darcy.

- :func:`bin_spheres`: exact porosity and specific surface per horizontal cell (spherical caps);
- :class:`DarcyColumn`: steady 1-D Darcy flow with a DG0 conductivity, solved with dolfinx
  (eqs. 3.6, 4.7); :func:`layered_column_head` is the exact series solution;
- :class:`SeepageColumn`: both, with Kozeny–Carman K (eq. 4.8), as the flow provider of a
  Darcy–DEM loop; :class:`UniformFlow` for prescribed fields;
- :class:`MirrorImages`, :class:`PeriodicImages`: neighbour-only images across lateral walls
  or periodic boundaries for the box inputs of ``predict_drag``;
- :class:`FluidForces`: drag (Stokes, CGM-V, CGM-S per cell, or the network via
  :func:`dragnet.dem_hook.predict_drag`) plus buoyancy on DEM spheres.

Importing this package is cheap: dolfinx is imported when a :class:`DarcyColumn` is built, and
yade never (the YADE adapter is :mod:`dragnet.dem_hook.yade`).
"""

from ._binning import (
    ColumnBins,
    bin_spheres,
    cell_index,
    sphere_cap_volume_below,
    sphere_slab_area,
    sphere_slab_volume,
)
from ._darcy import DarcyColumn, DarcySolution, layered_column_head, solve_darcy_column
from ._flow import LocalFlow, SeepageColumn, UniformFlow
from ._forces import (
    LAWS,
    FluidForces,
    ForceContext,
    buoyancy_force,
    cell_cgm_s_drag,
    cell_cgm_v_drag,
    stokes_drag,
)
from ._images import MirrorImages, PeriodicImages

__all__ = [
    "LAWS",
    "ColumnBins",
    "DarcyColumn",
    "DarcySolution",
    "FluidForces",
    "ForceContext",
    "LocalFlow",
    "MirrorImages",
    "PeriodicImages",
    "SeepageColumn",
    "UniformFlow",
    "bin_spheres",
    "buoyancy_force",
    "cell_cgm_s_drag",
    "cell_cgm_v_drag",
    "cell_index",
    "layered_column_head",
    "solve_darcy_column",
    "sphere_cap_volume_below",
    "sphere_slab_area",
    "sphere_slab_volume",
    "stokes_drag",
]
