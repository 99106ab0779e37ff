"""The x <-> z swap: pairs of cells it maps onto each other, and a record of one from the other."""

from __future__ import annotations

import math
import os
import socket
import time

__all__ = ["reflect_record", "swap_key", "swap_pairs"]

#: Columns that must agree between a cell and its x <-> z image (geometric invariants): a
#: record is reflected only onto a cell whose designed geometry matches its own to this
#: relative tolerance.
_INVARIANTS = ("d_over_D", "porosity", "porosity_skeleton", "cgm_v", "cgm_s", "L")
_INVARIANT_RTOL = 1e-12
#: Largest difference [m] of a swapped coordinate (case ids round to 0.1 µm).
_PLACEMENT_TOL = 1e-12


def swap_key(row, swapped: bool = False) -> tuple:
    """Key of a row's placement on the 0.1 µm grid of the case ids (``swapped``: of its image).

    Parameters
    ----------
    row : dict or object
        With ``packing``, ``d``, ``x``, ``y``, ``z`` [m] (keys or attributes).
    swapped : bool
        The key of the x <-> z image of the placement instead.
    """
    get = row.get if isinstance(row, dict) else lambda k: getattr(row, k)
    x, z = (get("z"), get("x")) if swapped else (get("x"), get("z"))
    return (get("packing"), round(get("d"), 10), round(x, 10), round(get("y"), 10), round(z, 10))


def swap_pairs(rows, include_self: bool = False, reflected: bool = True) -> list[tuple[dict, dict]]:
    """Pairs of rows whose cells the x <-> z swap maps onto each other.

    Swapping x and z maps every unit cell (SC, BCC, FCC, with its necks and clearances) onto
    another one: the flow runs along y and the x and z faces carry the same condition. The
    small sphere at (x, y, z) goes to (z, y, x) and the force (Fx, Fy, Fz) to (Fz, Fy, Fx), so
    two rows of such cells must have equal ``fem_drag`` and swapped transverse forces, up to
    their mesh errors (each cell is meshed on its own), unless one row is the other's mirror
    image (``reflected_from``, :func:`reflect_record`), when they agree exactly.

    Parameters
    ----------
    rows : iterable of dict
        Rows or records with ``case_id``, ``packing``, ``d``, ``x``, ``y``, ``z`` [m].
    include_self : bool
        Also return ``(row, row)`` for a cell on the plane x = z, which the swap maps onto
        itself (there Fx = Fz).
    reflected : bool
        Also return the pairs of which one row is the other's mirror image (``reflected_from``
        names the other); ``False`` for a precision check, which only independent solves make.

    Returns
    -------
    list of (dict, dict)
        Each pair once (the row with the smaller ``case_id`` first).
    """
    rows = list(rows)
    by_key = {swap_key(r): r for r in rows}
    pairs = []
    for r in rows:
        other = by_key.get(swap_key(r, swapped=True))
        if other is None:
            continue
        if other is r:
            if include_self:
                pairs.append((r, r))
        elif r["case_id"] < other["case_id"]:
            mirrored = other["case_id"] == r.get("reflected_from") or r["case_id"] == other.get(
                "reflected_from"
            )
            if mirrored and not reflected:
                continue
            pairs.append((r, other))
    return pairs


def reflect_record(source: dict, case, clearance: float | None = None) -> dict:
    """The record of ``case`` as the x <-> z mirror image of the solved record ``source``.

    The swap maps the cell of ``source`` onto that of ``case`` (same packing and diameter,
    small sphere at (z, y, x)): the Stokes solution of one is the other's with x and z
    exchanged. So every FEM value of ``source`` stands for ``case`` (drags, balance errors,
    flux, mesh statistics, solver, residual, settings), with ``fem_fx`` and ``fem_fz``
    exchanged and the mirror planes x and z exchanged; the geometric columns (porosity,
    CGM shares, offsets) are computed for ``case``'s own cell, and those that the swap leaves
    unchanged are checked against ``source``'s. ``reflected_from`` names ``source``.

    Parameters
    ----------
    source : dict
        An ``ok`` record that was solved (not itself a reflection).
    case : GridCase or dict
        The image case (``case_id``, ``packing``, ``d``, ``x``, ``y``, ``z`` [m]).
    clearance : float, optional
        Placement clearance [m] of the cell; default the record's.

    Returns
    -------
    dict
        A record of ``case`` (the keys of :data:`~dragnet.dataset.COLUMNS`, ``traceback``,
        ``record_version``), ``wall_time_s`` the time taken to make it.

    Raises
    ------
    ValueError
        ``source`` is not ok, is itself a reflection, or ``case`` is not its image (another
        packing, diameter or position, a cell on x = z, or geometric invariants that differ).
    """
    from dragnet.unitcells import UnitCell

    from ._record import _as_case, _clean, _now
    from ._schema import RECORD_VERSION

    t0 = time.perf_counter()
    started = _now()
    case = _as_case(case)
    sid = source.get("case_id")
    if source.get("status") != "ok":
        raise ValueError(f"record {sid} has status {source.get('status')!r}: only ok records")
    if source.get("reflected_from"):
        raise ValueError(
            f"record {sid} is itself the image of {source['reflected_from']}: reflect the "
            "solved record"
        )
    d = source.get("d")
    if source.get("packing") != case.packing or not abs(float(d or 0) - case.d) <= _PLACEMENT_TOL:
        raise ValueError(
            f"{case.case_id} ({case.packing}, d={case.d}) is not the x <-> z image of {sid} "
            f"({source.get('packing')}, d={source.get('d')})"
        )
    want = {"x": source["z"], "y": source["y"], "z": source["x"]}
    off = {k: abs(float(getattr(case, k)) - float(v)) for k, v in want.items()}
    if any(not o <= _PLACEMENT_TOL for o in off.values()):
        raise ValueError(
            f"{case.case_id} at ({case.x}, {case.y}, {case.z}) is not the x <-> z image of {sid} "
            f"(that image is at ({want['x']}, {want['y']}, {want['z']}))"
        )
    if abs(case.x - case.z) <= _PLACEMENT_TOL:
        raise ValueError(f"{case.case_id} lies on x = z: the swap maps it onto itself")
    clr = float(source["clearance"] if clearance is None else clearance)
    if clr != source.get("clearance"):
        raise ValueError(f"clearance={clr} differs from the record's {source.get('clearance')}")
    cell = UnitCell(case.params(clearance=clr))
    geo = dict(cell.features(), L=cell.L)
    bad = [
        f"{k} {geo[k]!r} vs {source.get(k)!r}"
        for k in _INVARIANTS
        if not (
            isinstance(source.get(k), int | float)
            and math.isclose(geo[k], source[k], rel_tol=_INVARIANT_RTOL, abs_tol=1e-300)
        )
    ]
    if bad:
        raise ValueError(f"{case.case_id} is not the x <-> z image of {sid}: " + "; ".join(bad))
    rec = {k: v for k, v in source.items() if k != "checksum"}
    rec.update(geo)
    rec.update(
        case_id=case.case_id,
        x=case.x,
        y=case.y,
        z=case.z,
        fem_fx=source.get("fem_fz"),
        fem_fz=source.get("fem_fx"),
        mirror={"x": "z", "z": "x"}.get(source.get("mirror"), source.get("mirror")),
        reflected_from=sid,
        error="",
        traceback="",
        started=started,
        worker=f"{socket.gethostname()}:{os.getpid()}",
        record_version=RECORD_VERSION,
    )
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["finished"] = _now()
    return _clean(rec)
