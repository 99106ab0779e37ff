"""``predict_drag()`` for DEM coupling loops and the YADE adapter (issue 6: not implemented yet).

Importing this package never imports yade.
"""

__all__: list[str] = []
