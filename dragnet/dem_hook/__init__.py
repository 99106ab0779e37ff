"""The drag network in a DEM code: :func:`predict_drag` and its bounding-volume inputs.

- :func:`predict_drag`: drag [N] on every particle of an assembly; small particles get the
  network's drag from a box centred on them, large ones CGM-S (Section 5.5 of the study).
- :func:`bounding_volumes`: those boxes' descriptors (porosity, specific surface, CGM-V and
  CGM-S shares, d/D, offsets to the nearest large particle in the flow frame).
- :func:`sphere_box_volume_area` (and ``sphere_box_volume``, ``sphere_box_area``): exact volume
  and surface of spheres inside axis-aligned boxes.
- :func:`release_kernel_memory`: free the scratch memory the C kernel keeps between calls.

Importing this package needs only numpy and scipy: never yade, torch, dolfinx or gmsh. The YADE
adapter is :mod:`dragnet.dem_hook.yade` (import it explicitly).
"""

from ._features import (
    BOX_FACTORS,
    FEATURE_NAMES,
    BoundingVolumes,
    bounding_volumes,
    flow_frame,
    small_mask,
)
from ._geometry import sphere_box_area, sphere_box_volume, sphere_box_volume_area
from ._predict import (
    OUT_OF_RANGE_POLICIES,
    DragInfo,
    default_model,
    predict_drag,
    release_kernel_memory,
)

__all__ = [
    "BOX_FACTORS",
    "FEATURE_NAMES",
    "OUT_OF_RANGE_POLICIES",
    "BoundingVolumes",
    "DragInfo",
    "bounding_volumes",
    "default_model",
    "flow_frame",
    "predict_drag",
    "release_kernel_memory",
    "small_mask",
    "sphere_box_area",
    "sphere_box_volume",
    "sphere_box_volume_area",
]
