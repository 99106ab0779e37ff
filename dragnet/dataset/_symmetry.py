"""Rows of a dataset that a symmetry of the unit cells maps onto each other."""

from __future__ import annotations

__all__ = ["swap_pairs"]


def swap_pairs(rows, include_self: bool = False) -> list[tuple[dict, dict]]:
    """Pairs of rows whose cells the x <-> z swap maps onto each other.

    Swapping x and z maps every unit cell (SC, BCC, FCC, with its necks and clearances) onto
    another one: the flow runs along y and the x and z faces carry the same condition. The
    small sphere at (x, y, z) goes to (z, y, x) and the force (Fx, Fy, Fz) to (Fz, Fy, Fx), so
    two rows of such cells must have equal ``fem_drag`` and swapped transverse forces, up to
    their mesh errors (each cell is meshed on its own).

    Parameters
    ----------
    rows : iterable of dict
        Rows or records with ``case_id``, ``packing``, ``d``, ``x``, ``y``, ``z`` [m].
    include_self : bool
        Also return ``(row, row)`` for a cell on the plane x = z, which the swap maps onto
        itself (there Fx = Fz).

    Returns
    -------
    list of (dict, dict)
        Each pair once (the row with the smaller ``case_id`` first).
    """
    rows = list(rows)

    def key(r, x, z):  # positions on the 0.1 µm grid of the case ids
        return (r["packing"], round(r["d"], 10), round(x, 10), round(r["y"], 10), round(z, 10))

    by_key = {key(r, r["x"], r["z"]): r for r in rows}
    pairs = []
    for r in rows:
        other = by_key.get(key(r, r["z"], r["x"]))
        if other is None:
            continue
        if other is r:
            if include_self:
                pairs.append((r, r))
        elif r["case_id"] < other["case_id"]:
            pairs.append((r, other))
    return pairs
