"""Case sources of a sweep: the Table 5.1 grid, random placements and a CSV of cases.

A case is a :class:`dragnet.unitcells.GridCase` (case_id, packing, d, x, y, z; metres) whatever
its source. Only the grid and the random cases are checked against the placement rules here;
the cases of a CSV are taken as they are, and an invalid one fails (and is recorded as failed)
when the sweep builds its cell.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Iterable

import numpy as np

from dragnet.unitcells import TABLE51, CellParams, GridCase, UnitCell, case_id, table51_cases
from dragnet.unitcells._cell import _check_packing

__all__ = ["grid_cases", "random_cases", "read_cases_csv", "write_cases_csv", "unique_cases"]

_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,199}$")
#: Decimal places [m] of random positions and diameters (0.1 µm, the resolution of case_id).
_RANDOM_DECIMALS = 7


def grid_cases(packing: str = "all", clearance: float = 0.0) -> list[GridCase]:
    """The valid Table 5.1 cases of one packing, or of all three (``"all"`` or None).

    In the stable order of :func:`dragnet.unitcells.table51_cases` (packing, d, x, y, z).
    """
    p = None if packing in (None, "all", "ALL") else _check_packing(packing)
    return table51_cases(p, clearance=clearance)


def random_cases(
    n: int, packing: str, seed: int = 0, clearance: float = 0.0, batch: int = 1024
) -> list[GridCase]:
    """``n`` random valid cases of one packing, reproducible from ``seed``.

    The diameter and each coordinate are drawn uniformly within the Table 5.1 range of the
    packing (its start and stop, :data:`dragnet.unitcells.TABLE51`) from
    ``numpy.random.default_rng(seed)``, rounded to 0.1 µm (so that the case_id is exact), and
    an invalid placement (see :meth:`UnitCell.valid_mask`, with ``clearance`` and a face
    clearance of ``clearance / 2``) or a repeated case is drawn again. Draws come in fixed
    batches, so the first ``n`` cases of a seed do not depend on ``n``. The placement rules
    are part of the draw: after dragnet 0.1.0 (face clearance ``clearance / 2``, before 0) a
    seed can give other cases than before from its first draw within that distance of a face
    on (the committed sets' seeds give the same cases).

    Parameters
    ----------
    n : int
        Number of cases (>= 0).
    packing : str
        SC, BCC or FCC.
    seed : int
        Seed of the generator.
    clearance : float
        Smallest allowed gap [m] to a large sphere or neck (half of it to a cell face).
    batch : int
        Draws per batch (part of the reproducibility contract: keep the default).
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"n={n!r} must be >= 0")
    p = _check_packing(packing)
    spec = TABLE51[p]
    lo = np.array([spec[k][0] for k in "dxyz"])
    hi = np.array([spec[k][2] for k in "dxyz"])
    rng = np.random.default_rng(seed)
    skel = UnitCell(CellParams(p, clearance=clearance))
    out: list[GridCase] = []
    seen: set[str] = set()
    for k in range(10_000):
        if len(out) >= n:
            break
        if k == 64 and not out:  # nothing valid in 65k draws: the clearance leaves no room
            raise ValueError(
                f"no valid {p} placement in {64 * batch} random draws with clearance="
                f"{clearance!r} m: use a smaller clearance (the study's cases use 2e-5 m)"
            )
        draw = np.round(rng.uniform(lo, hi, size=(batch, 4)), _RANDOM_DECIMALS)
        ok = skel.valid_mask(draw[:, 1:], draw[:, 0] / 2)
        for d, x, y, z in draw[ok]:
            cid = case_id(p, d, x, y, z)
            if cid in seen:
                continue
            seen.add(cid)
            out.append(GridCase(cid, p, float(d), float(x), float(y), float(z)))
            if len(out) >= n:
                break
    else:
        raise ValueError(f"could not draw {n} valid {p} cases (clearance={clearance!r} m)")
    return out


#: DictReader key of the values beyond the header (a trailing comma gives an empty one)
_EXTRA = "\0extra"


def read_cases_csv(path: str | os.PathLike) -> list[GridCase]:
    """Cases from a CSV file with the columns ``packing, d, x, y, z`` (metres).

    An optional ``case_id`` column names the cases (letters, digits, ``._+-``; it names the
    record file); without it, or where it is empty, the id is
    :func:`dragnet.unitcells.case_id`. Other columns are ignored. Placements are not checked
    here (``dragnet generate --cases`` checks them at its clearance before solving). A missing
    column, a value that is not a number, an unknown packing or a file that is not UTF-8 text
    raises :class:`ValueError` naming the line (or the file).
    """
    path = os.fspath(path)
    try:
        return _read_cases(path)
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{path}: not a UTF-8 text CSV file ({err.reason} at byte {err.start})"
        ) from None


def _read_cases(path: str) -> list[GridCase]:
    # utf-8-sig: a byte-order mark (spreadsheet exports) is not part of the first column name
    with open(path, newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f, restkey=_EXTRA)
        cols = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in ("packing", "d", "x", "y", "z") if c not in cols]
        if missing:
            raise ValueError(
                f"{path}: missing column(s) {missing}; need packing,d,x,y,z (case_id optional)"
            )
        out = []
        for row in reader:
            lineno = reader.line_num  # physical line: right after skipped blank lines too
            extra = [v for v in row.pop(_EXTRA, []) if (v or "").strip()]
            row = {(k or "").strip(): (v or "").strip() for k, v in row.items()}
            if not any(row.values()) and not extra:
                continue
            try:
                if extra:
                    raise ValueError(
                        f"{len(extra)} value(s) beyond the {len(cols)} header columns: {extra!r}"
                    )
                packing = _check_packing(row["packing"])
                vals = []
                for k in "dxyz":
                    try:
                        v = float(row[k])
                    except ValueError:
                        raise ValueError(f"{k}={row[k]!r} is not a number (metres)") from None
                    if not math.isfinite(v):
                        raise ValueError(f"{k}={row[k]!r} is not finite")
                    vals.append(v)
            except ValueError as e:
                raise ValueError(f"{path}, line {lineno}: {e}") from None
            cid = row.get("case_id") or case_id(packing, *vals)
            if not _ID_RE.match(cid):
                raise ValueError(
                    f"{path}, line {lineno}: case_id={cid!r} must match {_ID_RE.pattern}"
                )
            out.append(GridCase(cid, packing, *vals))
    return unique_cases(out)


def write_cases_csv(cases: Iterable[GridCase], path: str | os.PathLike) -> None:
    """Write cases as a CSV that :func:`read_cases_csv` reads back.

    Atomic: a reader sees the old file or the whole new one, never a shorter list of cases.
    """
    from dragnet._io import atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["case_id", "packing", "d", "x", "y", "z"])
    for c in cases:
        w.writerow([c.case_id, c.packing, repr(c.d), repr(c.x), repr(c.y), repr(c.z)])
    atomic_write_text(path, buf.getvalue())


def unique_cases(cases: Iterable[GridCase]) -> list[GridCase]:
    """The cases in order with exact repeats dropped; one id with two placements is an error."""
    out: dict[str, GridCase] = {}
    for c in cases:
        prev = out.get(c.case_id)
        if prev is None:
            out[c.case_id] = c
        elif prev != c:
            raise ValueError(f"case_id {c.case_id!r} names two different cases: {prev} and {c}")
    return list(out.values())
