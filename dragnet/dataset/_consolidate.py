"""All valid records of a dataset folder -> one CSV, sorted by case_id, written atomically."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
import os
from pathlib import Path

from dragnet.unitcells import RESOLUTIONS

from ._record import atomic_write_bytes, record_settings
from ._schema import COLUMNS, SCHEMA
from ._sweep import (
    MANIFEST_NAME,
    _recompute_reason,
    _stored_mesh_params,
    scan_records,
    stack_versions,
)

__all__ = ["consolidate", "Consolidation", "read_dataset_csv"]

log = logging.getLogger("dragnet.dataset")


@dataclasses.dataclass
class Consolidation:
    """What :func:`consolidate` wrote.

    Attributes
    ----------
    csv : str
        Path of the CSV.
    rows : int
        Data rows written.
    ok, failed : int
        Rows with status ``ok`` / ``failed``.
    invalid : dict
        Record files that were skipped (file name -> reason): truncated, checksum mismatch...
    stale : dict
        Valid records left out (case_id -> reason) because a sweep of the folder would
        recompute them: settings other than the folder's ``sweep.json``, or mesh settings
        that their resolution's name no longer gives their packing.
    """

    csv: str
    rows: int
    ok: int
    failed: int
    invalid: dict
    stale: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain-JSON representation."""
        return dataclasses.asdict(self)


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return repr(value)  # shortest exact round-trip
    return str(value)


def _add_faxen(rows: list[dict]) -> None:
    """Fill the derived ``faxen`` column (cheap: an interpolation per case)."""
    import numpy as np

    from dragnet.faxen import faxen_drag

    # ok rows only: a failed case may be an invalid placement (outside the cell, d <= 0), and
    # one such row must not cost its packing's other rows their value
    todo = [
        r
        for r in rows
        if r.get("faxen") is None and r.get("status") == "ok" and r.get("d") and r.get("packing")
    ]
    for key in {(r["packing"], r.get("L")) for r in todo}:
        sub = [r for r in todo if (r["packing"], r.get("L")) == key]
        try:
            vals = faxen_drag(
                key[0],
                np.array([r["d"] for r in sub], dtype=float),
                np.array([[r["x"], r["y"], r["z"]] for r in sub], dtype=float),
                L=float(key[1] or 0.01),
            )
        except (ValueError, FileNotFoundError) as err:
            log.warning("no Faxén column for %s: %s", key[0], err)
            continue
        for r, v in zip(sub, vals, strict=True):
            r["faxen"] = float(v)


def _stale_reason(rec: dict, manifest: dict | None) -> str | None:
    """Why a sweep of the folder would recompute ``rec`` (``Sweep``'s rule), else None."""
    settings = dp_mu = None
    if manifest is not None:
        from dragnet.stokes._results import StokesParams  # light: no dolfinx

        settings = record_settings(manifest)
        try:
            sp = StokesParams(mode=settings["mode"], **(manifest.get("stokes") or {}))
            dp_mu = {"dp": sp.dp, "mu": sp.mu}
        except (TypeError, ValueError):  # not settings a sweep could run: nothing to compare
            pass
    name = rec.get("resolution")
    if isinstance(name, str) and name in RESOLUTIONS:
        resolution = name
    elif manifest is not None:  # custom settings: the folder's
        resolution = _stored_mesh_params(manifest.get("mesh_params"))
    else:
        resolution = None
    why = _recompute_reason(rec, settings, dp_mu, resolution)
    return None if why is None else why[1]


def _standing_images(rows: list[dict], good: dict, stale: dict) -> tuple[list[dict], dict]:
    """The rows without the images whose source does not stand, and ``stale`` with them.

    ``Sweep``'s ``stale_image`` rule: an image (``reflected_from``) stands when its source
    has a record that stands, is a solved ok record and holds the values the image took.
    """
    from ._symmetry import image_problem

    keep = []
    for r in rows:
        why = None
        if r.get("status") == "ok" and r.get("reflected_from"):
            src_id = r["reflected_from"]
            why = image_problem(None if src_id in stale else good.get(src_id), r)
        if why is None:
            keep.append(r)
        else:
            stale[r["case_id"]] = why
    return keep, stale


def _read_manifest(out_dir: Path) -> dict | None:
    path = out_dir / MANIFEST_NAME
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} is unreadable ({e}); remove it to consolidate") from None


def _warn_mixed(rows: list[dict], out_dir: Path) -> None:
    """Warn about one placement under several ids, and mixed settings within a packing."""
    where = {}
    for r in rows:
        if r.get("d") is None:
            continue
        key = (r.get("packing"), r.get("d"), r.get("x"), r.get("y"), r.get("z"))
        where.setdefault(key, []).append(r["case_id"])
    dup = [ids for ids in where.values() if len(ids) > 1]
    if dup:
        log.warning(
            "%s: %d placement(s) stored under several case ids (first: %s): they would count "
            "twice in a training split",
            out_dir,
            len(dup),
            dup[0],
        )
    settings = {}
    for r in rows:
        if r.get("status") != "ok":
            continue
        mp = _stored_mesh_params(r.get("mesh_params") or "")
        # compared as they mesh this packing (a factor for another packing changes nothing)
        mesh = repr(mp.for_packing(r["packing"])) if mp is not None else r.get("mesh_params")
        key = (r.get("resolution"), mesh, r.get("clearance"), r.get("mode"))
        key += (r.get("dp"), r.get("mu"), tuple(stack_versions(r.get("versions")).items()))
        settings.setdefault(r.get("packing"), {}).setdefault(key, []).append(r["case_id"])
    for pk, by in settings.items():
        if len(by) > 1:
            log.warning(
                "%s: the %s records were made with %d different settings (resolution, mesh, "
                "clearance, mode, dp, mu, dolfinx/gmsh/PETSc major.minor); see their columns",
                out_dir,
                pk,
                len(by),
            )


def consolidate(
    out_dir: str | os.PathLike,
    csv_path: str | os.PathLike | None = None,
    include_failed: bool = True,
) -> Consolidation:
    """Write every valid record of ``out_dir`` into one CSV, sorted by case_id.

    Parameters
    ----------
    out_dir : path
        Dataset folder of a :class:`Sweep`.
    csv_path : path, optional
        Output CSV (parent folders are created); default ``out_dir/dataset.csv``. Written
        atomically: a reader sees the old file or the new one.
    include_failed : bool
        Also write the failed cases (``status = failed``, solver columns empty).

    Returns
    -------
    Consolidation
        Columns are :data:`dragnet.dataset.COLUMNS` (see ``data/README.md``); floats are written
        with the shortest representation that reads back exactly, missing values as empty
        cells. Invalid record files are skipped (and logged), never read as data.
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ValueError(f"{out_dir} is not a dataset folder (no such directory)")
    if not (out_dir / "records").is_dir() and not (out_dir / "sweep.json").is_file():
        # e.g. the parent of the dataset folders: an empty CSV could replace a real one
        raise ValueError(f"{out_dir} is not a dataset folder (no records/ and no sweep.json)")
    csv_path = Path(csv_path) if csv_path is not None else out_dir / "dataset.csv"
    manifest = _read_manifest(out_dir)
    good, bad = scan_records(out_dir)
    for name, why in bad.items():
        log.warning("skipping invalid record %s: %s", name, why)
    rows, stale = [], {}
    for k in sorted(good):
        why = _stale_reason(good[k], manifest)
        if why is None:
            rows.append(good[k])
        else:
            stale[good[k]["case_id"]] = why
    rows, stale = _standing_images(rows, good, stale)
    if stale:
        first = next(iter(stale.items()))
        log.warning(
            "%s: %d record(s) left out, a sweep of the folder would recompute them (first: %s: %s)",
            out_dir,
            len(stale),
            *first,
        )
    _warn_mixed(rows, out_dir)
    if not include_failed:
        rows = [r for r in rows if r.get("status") == "ok"]
    _add_faxen(rows)
    for r in rows:
        if r.get("status") == "ok" and "mirror" not in r:
            r["mirror"] = "none"  # records before version 2: all solved on the whole cell
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in COLUMNS])
    atomic_write_bytes(csv_path, buf.getvalue().encode("utf-8"))
    n_ok = sum(1 for r in rows if r.get("status") == "ok")
    return Consolidation(str(csv_path), len(rows), n_ok, len(rows) - n_ok, bad, stale)


def read_dataset_csv(csv_path: str | os.PathLike) -> list[dict]:
    """Read a consolidated CSV back, with values typed by :data:`SCHEMA`.

    An empty number or flag reads as None; a text column stays a str (``""`` when empty).
    """
    conv = {"str": str, "float": float, "int": int}
    out = []
    with open(csv_path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            rec = {}
            for k, v in row.items():
                col = SCHEMA.get(k)
                if col is None or col.dtype == "str":
                    rec[k] = v
                else:
                    rec[k] = None if v == "" else conv[col.dtype](v)
            out.append(rec)
    return out
