"""dragnet: pore-scale drag on spheres, coarse-grid weights and a neural drag law for DEM.

Importing :mod:`dragnet` is cheap: no dolfinx, gmsh, torch or yade is imported until a
function that needs them is called.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
