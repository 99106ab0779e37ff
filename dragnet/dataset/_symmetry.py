"""Symmetries of the cell problem: pairs of cells they map onto each other, records of images.

Two maps take every unit cell (SC, BCC, FCC, with its necks and clearances) onto another one
and its Stokes solution onto the other's, exactly:

``xz``
    The swap of x and z: the skeletons are symmetric in the plane x = z, the flow runs along
    y and the x and z faces carry the same condition. (x, y, z) -> (z, y, x); a force
    (Fx, Fy, Fz) -> (Fz, Fy, Fx); the mirror planes x = L/2 and z = L/2 exchange.
``y``
    The mirror image in y = L/2 with the flow reversed: the skeletons are symmetric in that
    plane, and Stokes flow is reversible, so the mirrored flow with its velocity negated (and
    the pressure p -> ΔP − p) is the flow through the mirrored cell at the same ΔP, inlet and
    outlet conditions included (pressure and zero tangential velocity). (x, y, z) ->
    (x, L − y, z); (Fx, Fy, Fz) -> (−Fx, Fy, −Fz); the drag, flux and balance errors stay.
``xz+y``
    Both: (x, y, z) -> (z, L − y, x); (Fx, Fy, Fz) -> (−Fz, Fy, −Fx).
"""

from __future__ import annotations

import math
import os
import socket
import time

__all__ = [
    "TRANSFORMS",
    "image_key",
    "image_mismatch",
    "image_problem",
    "map_force",
    "reflect_record",
    "swap_pairs",
]

#: The maps of :func:`reflect_record`, in the order they are tried.
TRANSFORMS = ("xz", "y", "xz+y")

#: Columns that must agree between a cell and its x <-> z image (geometric invariants): a
#: record is reflected only onto a cell whose designed geometry matches its own to this
#: relative tolerance.
_INVARIANTS = ("d_over_D", "porosity", "porosity_skeleton", "cgm_v", "cgm_s", "L")
_INVARIANT_RTOL = 1e-12
#: Columns an image takes from its source unchanged: the solve's values that the maps leave
#: alone, and its settings (the small sphere's transverse forces and the mirror planes are
#: mapped; the geometric columns are computed for the image's own cell).
_COPIED = (
    "packing",
    "d",
    "porosity_mesh",
    "fem_drag",
    "fem_drag_surface",
    "fem_fy",
    "balance_error",
    "balance_error_variational",
    "flux",
    "permeability",
    "n_cells",
    "n_dofs",
    "iterations",
    "residual",
    "solver",
    "mode",
    "resolution",
    "clearance",
    "dp",
    "mu",
    "mesh_params",
    "versions",
    "status",
)
#: Largest difference [m] of a mapped coordinate from the image's (round-off).
_PLACEMENT_TOL = 1e-12


def _get(row):
    return row.get if isinstance(row, dict) else lambda k: getattr(row, k)


def image_key(row, transform: str | None = None, L: float | None = None) -> tuple:
    """Key of the placement of a row's image under ``transform`` (None: of the row itself).

    Parameters
    ----------
    row : dict or object
        With ``packing``, ``d``, ``x``, ``y``, ``z`` [m] (keys or attributes), and ``L`` [m]
        for the maps with ``y`` unless given.
    transform : {None, "xz", "y", "xz+y"}
        The map (:data:`TRANSFORMS`).
    L : float, optional
        Cell side [m] (default: the row's ``L``, else the Table 5.1 cell's 0.01 m).
    """
    get = _get(row)
    x, y, z = get("x"), get("y"), get("z")
    if transform not in (None, *TRANSFORMS):
        raise ValueError(f"transform={transform!r} is not one of {(None, *TRANSFORMS)}")
    if transform is not None:
        x, y, z = _image(x, y, z, L if L is not None else _side(row), transform)
    return (get("packing"), round(get("d"), 10), round(x, 10), round(y, 10), round(z, 10))


def _side(row) -> float:
    """Cell side [m] of a row: its ``L``, else that of :class:`~dragnet.unitcells.CellParams`."""
    try:
        side = _get(row)("L")
    except (KeyError, AttributeError):
        side = None
    if side is None:
        from dragnet.unitcells import CellParams

        side = CellParams.L
    return float(side)


def _image(x: float, y: float, z: float, side: float, transform: str) -> tuple:
    """The small sphere's centre (x, y, z) [m] mapped by ``transform``."""
    if transform in ("y", "xz+y"):
        y = side - y
    if transform in ("xz", "xz+y"):
        x, z = z, x
    return x, y, z


def map_force(force, transform: str) -> tuple:
    """A small sphere's force (Fx, Fy, Fz) on the image cell under ``transform``.

    ``xz``: (Fz, Fy, Fx); ``y``: (−Fx, Fy, −Fz); ``xz+y``: (−Fz, Fy, −Fx). Components may be
    None (kept None).
    """
    fx, fy, fz = force
    if transform not in TRANSFORMS:
        raise ValueError(f"transform={transform!r} is not one of {TRANSFORMS}")
    if transform in ("y", "xz+y"):  # + 0.0: no negative zeros
        fx, fz = (None if fx is None else -fx + 0.0), (None if fz is None else -fz + 0.0)
    if transform in ("xz", "xz+y"):
        fx, fz = fz, fx
    return fx, fy, fz


def swap_pairs(
    rows, include_self: bool = False, reflected: bool = True, transform: str = "xz"
) -> list[tuple[dict, dict]]:
    """Pairs of rows whose cells the x <-> z swap (or another map) takes onto each other.

    Swapping x and z maps every unit cell (SC, BCC, FCC, with its necks and clearances) onto
    another one: the flow runs along y and the x and z faces carry the same condition. The
    small sphere at (x, y, z) goes to (z, y, x) and the force (Fx, Fy, Fz) to (Fz, Fy, Fx), so
    two rows of such cells must have equal ``fem_drag`` and swapped transverse forces, up to
    their mesh errors (each cell is meshed on its own), unless a row is the image of a
    solved record (``reflected_from``, :func:`reflect_record`).

    Parameters
    ----------
    rows : iterable of dict
        Rows or records with ``case_id``, ``packing``, ``d``, ``x``, ``y``, ``z`` [m].
    include_self : bool
        Also return ``(row, row)`` for a cell on the plane x = z, which the swap maps onto
        itself (there Fx = Fz).
    reflected : bool
        Also return the pairs with a row that is an image of a solved record
        (``reflected_from``, :func:`reflect_record`); ``False`` for a precision check, which
        only two independent solves make.
    transform : {"xz", "y", "xz+y"}
        The map (module docstring); with ``y`` the forces map as :func:`map_force` says.

    Returns
    -------
    list of (dict, dict)
        Each pair once (the row with the smaller ``case_id`` first).
    """
    rows = list(rows)
    if transform not in TRANSFORMS:
        raise ValueError(f"transform={transform!r} is not one of {TRANSFORMS}")
    by_key = {image_key(r): r for r in rows}
    pairs = []
    for r in rows:
        other = by_key.get(image_key(r, transform))
        if other is None:
            continue
        if other is r:
            if include_self:
                pairs.append((r, r))
        elif r["case_id"] < other["case_id"]:
            if not reflected and (r.get("reflected_from") or other.get("reflected_from")):
                continue
            pairs.append((r, other))
    return pairs


def _mapped(source: dict, transform: str) -> dict:
    """The small sphere's transverse forces and the mirror planes of ``source``'s image."""
    fx, _, fz = map_force((source.get("fem_fx"), None, source.get("fem_fz")), transform)
    mirror = source.get("mirror")
    if transform in ("xz", "xz+y"):
        mirror = {"x": "z", "z": "x"}.get(mirror, mirror)
    return {"fem_fx": fx, "fem_fz": fz, "mirror": mirror}


def image_mismatch(source: dict, image: dict) -> list[str]:
    """How an image record differs from what :func:`reflect_record` makes of ``source``.

    Compares the values an image takes from its source (the solve's, its settings, and the
    mapped transverse forces and mirror planes), not the geometric columns or the times; an
    empty list when they agree. For a record whose ``reflected_from`` is ``source``.
    """
    from ._record import _clean

    if image.get("reflection") not in TRANSFORMS:
        return ["reflection"]
    if image_key(source, image["reflection"]) != image_key(image):
        return ["placement"]
    want = _clean(
        {**{k: source.get(k) for k in _COPIED}, **_mapped(source, image.get("reflection"))}
    )
    return [k for k, v in want.items() if image.get(k) != v]


def image_problem(source: dict | None, image: dict) -> str | None:
    """Why an image record does not stand on ``source``, else None.

    ``source`` None: its source has no record that stands. The one rule of sweeps
    (``stale_image``) and consolidation.
    """
    src_id = image["reflected_from"]
    if source is None:
        return f"its source {src_id} has no record that stands"
    if source.get("status") != "ok" or source.get("reflected_from"):
        return f"its source {src_id} is not a solved ok record"
    diff = image_mismatch(source, image)
    if diff:
        return f"its source {src_id} holds other values ({', '.join(diff)})"
    return None


def _takes(source: dict, case, side: float, transform: str) -> bool:
    """Whether ``transform`` takes ``source``'s small sphere onto ``case``'s."""
    want = _image(source["x"], source["y"], source["z"], side, transform)
    have = (case.x, case.y, case.z)
    return all(abs(float(a) - float(b)) <= _PLACEMENT_TOL for a, b in zip(have, want, strict=True))


def reflect_record(
    source: dict, case, clearance: float | None = None, transform: str | None = None
) -> dict:
    """The record of ``case`` as the image of the solved record ``source`` under a symmetry.

    A map of :data:`TRANSFORMS` (module docstring) takes the cell of ``source`` onto that of
    ``case`` (same packing and diameter) and its Stokes solution onto the other's. So every
    FEM value of ``source`` stands for ``case`` (drags, balance errors, flux, mesh statistics,
    solver, residual, settings), with the small sphere's force components and the mirror
    planes mapped (``xz``: ``fem_fx`` <-> ``fem_fz``, planes x <-> z; ``y``: ``fem_fx`` and
    ``fem_fz`` negated); the geometric columns (porosity, CGM shares, offsets) are computed for
    ``case``'s own cell, and those that the maps leave unchanged are checked against
    ``source``'s. ``reflected_from`` names ``source`` and ``reflection`` the map.

    Parameters
    ----------
    source : dict
        An ``ok`` record that was solved (not itself an image).
    case : GridCase or dict
        The image case (``case_id``, ``packing``, ``d``, ``x``, ``y``, ``z`` [m]).
    clearance : float, optional
        Placement clearance [m] of the cell; default the record's.
    transform : {"xz", "y", "xz+y"}, optional
        The map; default the first of :data:`TRANSFORMS` that takes ``source``'s small
        sphere onto ``case``'s.

    Returns
    -------
    dict
        A record of ``case`` (the keys of :data:`~dragnet.dataset.COLUMNS`, ``traceback``,
        ``record_version``), ``wall_time_s`` the time taken to make it.

    Raises
    ------
    ValueError
        ``source`` is not ok, is itself an image, or ``case`` is not its image (another
        packing, diameter or position, the same placement, or geometric invariants that
        differ).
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
            f"{case.case_id} ({case.packing}, d={case.d}) is not an image of {sid} "
            f"({source.get('packing')}, d={source.get('d')})"
        )
    side = float(source["L"])
    if all(
        abs(float(getattr(case, k)) - float(source[k])) <= _PLACEMENT_TOL for k in ("x", "y", "z")
    ):
        raise ValueError(f"{case.case_id} is the placement of {sid} itself, not an image")
    if transform is None:
        transform = next((t for t in TRANSFORMS if _takes(source, case, side, t)), None)
    elif transform not in TRANSFORMS:
        raise ValueError(f"transform={transform!r} is not one of {TRANSFORMS}")
    if transform is None or not _takes(source, case, side, transform):
        raise ValueError(
            f"{case.case_id} at ({case.x}, {case.y}, {case.z}) is not the image of {sid} at "
            f"({source['x']}, {source['y']}, {source['z']}) under "
            + (f"{transform!r}" if transform else f"any of {TRANSFORMS}")
        )
    clr = source.get("clearance") if clearance is None else clearance
    if not isinstance(clr, int | float) or clr != source.get("clearance"):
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
        raise ValueError(f"{case.case_id} is not an image of {sid}: " + "; ".join(bad))
    from ._schema import COLUMNS

    rec = dict.fromkeys(COLUMNS)
    rec.update({k: source.get(k) for k in _COPIED})
    rec.update(geo)
    rec.update(_mapped(source, transform))
    rec.update(
        case_id=case.case_id,
        x=case.x,
        y=case.y,
        z=case.z,
        faxen=None,  # derived at consolidation, for this cell
        reflected_from=sid,
        reflection=transform,
        error="",
        traceback="",
        started=started,
        worker=f"{socket.gethostname()}:{os.getpid()}",
        record_version=RECORD_VERSION,
    )
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["finished"] = _now()
    return _clean(rec)
