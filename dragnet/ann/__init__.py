"""The 7-20-20-1 Levenberg–Marquardt drag network (issue 5: not implemented yet).

Importing this package is cheap; torch will be imported only by the functions that train.
"""

__all__: list[str] = []
