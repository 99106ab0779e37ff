"""One case: solve it into a flat record; write and read record files safely.

A record file ``records/<case_id>.json`` holds the flat record (the keys of
:data:`~dragnet.dataset.SCHEMA`, plus ``traceback`` and ``record_version``) and a ``checksum``:
the SHA-256 of the canonical JSON of the record without the checksum. It is written atomically
(temporary file in the same folder, fsync, ``os.replace``), so a reader sees the old file or
the new one, never a mix; a truncated or edited file fails the checksum and is never used.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import socket
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path

from dragnet._io import atomic_write_bytes
from dragnet.unitcells import RESOLUTIONS, GridCase, MeshParams, UnitCell

from ._schema import COLUMNS, RECORD_VERSION

__all__ = [
    "run_case",
    "failed_record",
    "record_checksum",
    "write_record",
    "read_record",
    "RecordError",
]


class RecordError(ValueError):
    """A record file that is unreadable, truncated, or fails its checksum."""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _clean(obj):
    """``obj`` as strict JSON data: tuples as lists, numpy scalars as numbers, NaN/inf as None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str):
        return _clean(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _json_str(obj) -> str:
    return json.dumps(_clean(obj), sort_keys=True, separators=(",", ":"))


def _alike_names(resolution, packing: str) -> list[str]:
    """The :data:`RESOLUTIONS` names that mesh a cell of ``packing`` as ``resolution`` does.

    In :data:`RESOLUTIONS` order (:meth:`MeshParams.for_packing`).
    """
    mine = resolution.for_packing(packing)
    return [n for n, mp in RESOLUTIONS.items() if mp.for_packing(packing) == mine]


def _resolution_name(resolution, packing: str | None = None, prefer: str | None = None) -> str:
    """The :data:`RESOLUTIONS` name of ``resolution`` (a name or :class:`MeshParams`).

    With ``packing``, a name that meshes a cell of that packing alike
    (:meth:`MeshParams.for_packing`): a resolution refined for one packing keeps the name of
    the records of the others. Several names may mesh a packing alike (``fast`` and
    ``production`` on BCC): ``prefer`` (e.g. the record's own name) if it is one of them, else
    the name of exactly these settings, else the first in :data:`RESOLUTIONS` order. Else
    ``"custom"``.
    """
    if isinstance(resolution, str):
        return resolution
    alike = []
    if packing is not None:
        alike = _alike_names(resolution, packing)
        if prefer in alike:
            return prefer
    for name, mp in RESOLUTIONS.items():
        if mp == resolution:
            return name
    return alike[0] if alike else "custom"


def _blank(case: GridCase, resolution, clearance: float, mode: str) -> dict:
    rec = dict.fromkeys(COLUMNS)
    rec.update(
        case_id=case.case_id,
        packing=case.packing,
        d=case.d,
        x=case.x,
        y=case.y,
        z=case.z,
        mode=mode,
        resolution=_resolution_name(resolution),
        clearance=float(clearance),
        error="",
        worker=f"{socket.gethostname()}:{os.getpid()}",
        traceback="",
        record_version=RECORD_VERSION,
    )
    # the settings it is solved (or fails) with: a sweep redoes a failed case too once they
    # change; an ok record stores those of its solve
    try:
        rec["mesh_params"] = _json_str(mesh_params_dict(resolution))
    except (KeyError, TypeError):  # not a resolution: the case fails and says so
        pass
    return rec


def _as_case(case) -> GridCase:
    if isinstance(case, GridCase):
        return case
    if isinstance(case, dict):
        return GridCase(**{k: case[k] for k in ("case_id", "packing", "d", "x", "y", "z")})
    return GridCase(case.case_id, case.packing, case.d, case.x, case.y, case.z)


def failed_record(
    case,
    resolution,
    clearance: float,
    mode: str,
    error: BaseException | str,
    started: str | None = None,
    tb: str = "",
) -> dict:
    """The record of a case that failed with ``error`` (solver columns empty)."""
    case = _as_case(case)
    rec = _blank(case, resolution, clearance, mode)
    msg = error if isinstance(error, str) else f"{type(error).__name__}: {error}"
    rec.update(
        status="failed",
        error=" ".join(str(msg).split()) or "failed",
        started=started or _now(),
        finished=_now(),
        traceback=tb,
    )
    return _clean(rec)


def run_case(
    case,
    resolution="production",
    clearance: float = 2e-5,
    mode: str = "cell",
    comm=None,
    raise_errors: bool = False,
    **stokes_kw,
) -> dict:
    """Build the cell of ``case``, solve Stokes flow in it and return its flat record.

    Parameters
    ----------
    case : GridCase (or anything with case_id, packing, d, x, y, z)
        The case; lengths in metres.
    resolution : str or MeshParams
        Mesh resolution (a name of :data:`dragnet.unitcells.RESOLUTIONS` or settings).
    clearance : float
        Placement clearance [m] of the cell (a closer small sphere fails the case).
    mode : {"cell", "periodic"}
        Boundary conditions (:class:`dragnet.stokes.StokesParams`).
    comm : MPI communicator, optional
        Communicator of the solve; ``MPI.COMM_SELF`` by default (one case per process).
    raise_errors : bool
        Re-raise an error instead of returning a ``failed`` record.
    **stokes_kw
        Other :class:`dragnet.stokes.StokesParams` fields (``mu``, ``dp``, ``solver``...);
        ``symmetry=True`` solves a cell with mirror planes on its reduced part (the record's
        ``mirror``).

    Returns
    -------
    dict
        The keys of :data:`dragnet.dataset.COLUMNS` (see ``data/README.md`` for units), plus
        ``traceback`` and ``record_version``. ``status`` is ``"ok"`` or ``"failed"`` (with
        ``error`` and the solver values ``None``). Plain JSON types, NaN as None.
    """
    case = _as_case(case)
    started = _now()
    t0 = time.perf_counter()
    rec = _blank(case, resolution, clearance, mode)
    rec["started"] = started
    solved = {}  # the solver columns, once the solve has given them
    try:
        from mpi4py import MPI

        from dragnet.stokes import StokesParams, solve

        if isinstance(resolution, str) and resolution not in RESOLUTIONS:
            raise ValueError(f"resolution={resolution!r} is not one of {sorted(RESOLUTIONS)}")
        if not isinstance(resolution, str | MeshParams):
            raise ValueError(f"resolution={resolution!r} must be a name or MeshParams")
        params = StokesParams(mode=mode, **stokes_kw)
        rec.update(dp=params.dp, mu=params.mu)
        cell = UnitCell(case.params(clearance=clearance))
        rec["L"] = cell.L
        rec.update(cell.features())
        res = solve(cell, resolution, params, comm=comm or MPI.COMM_SELF)
        small = res.force("small")
        solved = dict(
            porosity_mesh=res.porosity,
            fem_drag=res.small_drag_normalized,
            fem_drag_surface=res.small_drag_surface_normalized,
            fem_fx=small.F[0],
            fem_fy=small.F[1],
            fem_fz=small.F[2],
            **res.diagnostics(),
            mirror=res.mirror_label,
        )
        rec.update(
            solved,
            mesh_params=_json_str(res.mesh_params),
            versions=_json_str(res.versions or {}),
            status="ok",
        )
        # a stored FEM number comes with a finite residual and balance: a NaN is a failure,
        # not an ok record with empty columns
        bad = [
            k
            for k in (
                "fem_drag",
                "fem_fy",
                "residual",
                "balance_error",
                "balance_error_variational",
            )
            if not (isinstance(rec.get(k), int | float) and math.isfinite(rec[k]))
        ]
        if bad:
            raise FloatingPointError(
                "non-finite " + ", ".join(f"{k}={rec.get(k)!r}" for k in bad) + " from the solve"
            )
    except Exception as err:
        if raise_errors:
            raise
        rec.update(
            status="failed",
            error=" ".join(f"{type(err).__name__}: {err}".split()),
            traceback=traceback.format_exc(limit=20),
        )
        # a failed record has empty solver columns (data/README.md; _blank starts them empty):
        # whatever the solve set before the failure was found goes (its mesh settings and
        # versions stay: the attempt)
        for k in solved:
            rec[k] = None
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["finished"] = _now()
    return _clean(rec)


def _canonical(rec: dict) -> bytes:
    body = {k: v for k, v in rec.items() if k != "checksum"}
    return json.dumps(
        body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    ).encode()


def record_checksum(rec: dict) -> str:
    """SHA-256 (hex) of the canonical JSON of ``rec`` without its ``checksum`` key."""
    return hashlib.sha256(_canonical(rec)).hexdigest()


def write_record(records_dir: str | os.PathLike, rec: dict) -> Path:
    """Write ``rec`` (with a fresh checksum) to ``records_dir/<case_id>.json`` atomically."""
    rec = _clean({k: v for k, v in rec.items() if k != "checksum"})
    rec["checksum"] = record_checksum(rec)
    data = json.dumps(rec, sort_keys=True, indent=1, ensure_ascii=True, allow_nan=False) + "\n"
    return atomic_write_bytes(Path(records_dir) / f"{rec['case_id']}.json", data.encode())


def read_record(path: str | os.PathLike) -> dict:
    """A record file's record, after checking it; :class:`RecordError` when it is not valid.

    Valid means: readable JSON object, a ``checksum`` equal to :func:`record_checksum` of the
    rest, and a ``case_id`` equal to the file name.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        rec = json.loads(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordError(f"{path.name}: unreadable ({type(e).__name__}: {e})") from None
    if not isinstance(rec, dict):
        raise RecordError(f"{path.name}: not a JSON object")
    stored = rec.get("checksum")
    if not isinstance(stored, str):
        raise RecordError(f"{path.name}: no checksum")
    try:
        actual = record_checksum(rec)
    except (TypeError, ValueError) as e:
        raise RecordError(f"{path.name}: not canonical JSON ({e})") from None
    if stored != actual:
        raise RecordError(
            f"{path.name}: checksum mismatch (stored {stored[:12]}..., content {actual[:12]}...)"
        )
    if rec.get("case_id") != path.stem:
        raise RecordError(f"{path.name}: case_id {rec.get('case_id')!r} is not the file name")
    return rec


def record_settings(rec: dict) -> dict:
    """The sweep settings a record was computed with."""
    return {k: rec.get(k) for k in ("resolution", "clearance", "mode")}


def mesh_params_dict(resolution) -> dict:
    """``dataclasses.asdict`` of a resolution's :class:`MeshParams`."""
    mp = RESOLUTIONS[resolution] if isinstance(resolution, str) else resolution
    return dataclasses.asdict(mp)
