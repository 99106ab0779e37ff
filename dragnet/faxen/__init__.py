"""Faxén's law on the undisturbed skeleton flow: a physics baseline and network input.

The skeleton flow of each packing comes from one skeleton-only Stokes solve, shipped as a small
field file (``dragnet/faxen/data/<packing>.npz``, rebuilt by ``scripts/build_faxen_fields.py``).
"""

from ._field import FIELD_DIR, SkeletonField, compute_skeleton_field, load_field
from ._law import faxen_drag

__all__ = ["FIELD_DIR", "SkeletonField", "compute_skeleton_field", "faxen_drag", "load_field"]
