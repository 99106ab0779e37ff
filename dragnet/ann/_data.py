"""Training data from a consolidated dataset CSV: features, target, provenance hashes."""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

__all__ = [
    "DERIVED",
    "FEATURES",
    "STUDY_FEATURES",
    "TARGET",
    "TrainingData",
    "read_training_csv",
    "case_ids_sha256",
]

#: The study's seven inputs (SPEC §4): CGM-V, CGM-S, d/D, porosity and the signed offsets.
STUDY_FEATURES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "dx", "dy", "dz")
#: The default inputs: the study's, with the offsets' magnitudes. The drag along the flow is
#: even in each offset (the cubic cells are mirror symmetric through every lattice centre, and
#: Stokes flow is reversible, which covers the flow direction too), while the Table 5.1 grid
#: samples one sign only (e.g. SC x >= L/2): with signed offsets a DEM particle on the other
#: side would fall outside the training range.
FEATURES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "abs_dx", "abs_dy", "abs_dz")
#: Inputs computed from a CSV column: name -> (column, function).
DERIVED = {f"abs_{c}": (c, abs) for c in ("dx", "dy", "dz")}
#: The target column: resolved drag share F_y / (dP L^2).
TARGET = "fem_drag"


def case_ids_sha256(case_ids: Sequence[str]) -> str:
    """SHA-256 of the sorted case ids joined by newlines (identifies a set of rows)."""
    return hashlib.sha256("\n".join(sorted(case_ids)).encode()).hexdigest()


@dataclass(frozen=True, eq=False)
class TrainingData:
    """The usable rows of a dataset CSV (``status == "ok"``, finite features and target).

    Attributes
    ----------
    X : numpy.ndarray
        Features ``(N, n_features)`` in the order of ``feature_names``.
    y : numpy.ndarray
        Target ``(N,)``.
    case_ids : tuple of str
        Case id per row (CSV order).
    columns : dict of str to numpy.ndarray
        Other numeric columns per row (``cgm_v``, ``cgm_s``, ``d_over_D``, ...), for evaluation.
    packing : tuple of str
        Packing per row.
    feature_names : tuple of str
    target_name : str
    path : pathlib.Path
    sha256 : str
        SHA-256 of the CSV file's bytes.
    n_rows, n_skipped : int
        Rows in the file and rows left out (failed or missing values).
    length_scale : float
        The cell side ``L`` [m] (one value for the whole file).
    """

    X: np.ndarray
    y: np.ndarray
    case_ids: tuple[str, ...]
    columns: dict
    packing: tuple[str, ...]
    feature_names: tuple[str, ...]
    target_name: str
    path: Path
    sha256: str
    n_rows: int
    n_skipped: int
    length_scale: float

    @property
    def case_ids_sha256(self) -> str:
        """:func:`case_ids_sha256` of the rows."""
        return case_ids_sha256(self.case_ids)

    def rows(self, keep) -> TrainingData:
        """The data restricted to the rows where the boolean mask ``keep`` is true.

        Rows left out are added to ``n_skipped``; the file's hash and row count stay.
        """
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != self.y.shape:
            raise ValueError(f"mask of shape {keep.shape}, expected {self.y.shape}")
        idx = np.flatnonzero(keep)
        return replace(
            self,
            X=self.X[idx],
            y=self.y[idx],
            case_ids=tuple(self.case_ids[i] for i in idx),
            columns={k: np.asarray(v)[idx] for k, v in self.columns.items()},
            packing=tuple(self.packing[i] for i in idx),
            n_skipped=self.n_skipped + int(keep.size - idx.size),
        )

    def subset(self, case_ids: Sequence[str]) -> np.ndarray:
        """Row indices of ``case_ids`` (ValueError naming the ids that are missing)."""
        where = {c: i for i, c in enumerate(self.case_ids)}
        missing = [c for c in case_ids if c not in where]
        if missing:
            raise ValueError(
                f"{self.path}: {len(missing)} case ids not found (e.g. {missing[0]!r})"
            )
        return np.array([where[c] for c in case_ids], dtype=np.int64)


def _float(v: str) -> float:
    try:
        return float(v) if v != "" else math.nan
    except ValueError:
        return math.nan


def read_training_csv(
    path, features: Sequence[str] = FEATURES, target: str = TARGET
) -> TrainingData:
    """Read the rows usable for training from a dataset CSV (:mod:`dragnet.dataset` schema).

    Rows whose ``status`` is not ``ok`` are skipped (failed solves keep their row). Raises
    ValueError for a missing column, an unreadable file, no usable row, a row of any status
    with too few or too many fields (a damaged file), or an ``ok`` row with a feature or
    target that is empty, not a number or not finite (the message names the line, the column
    and the value).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such data file")
    raw = path.read_bytes()  # read once: the hash and the rows describe the same bytes
    sha = hashlib.sha256(raw).hexdigest()
    try:
        reader = csv.DictReader(io.StringIO(raw.decode("utf-8")))
        header = reader.fieldnames or []
        lines = [(reader.line_num, row) for row in reader]  # physical line of each row
        rows = [row for _, row in lines]
    except (UnicodeDecodeError, csv.Error) as err:
        raise ValueError(f"{path}: not a readable CSV file: {err}") from None
    extra = ("cgm_v", "cgm_s", "faxen", "d_over_D", "porosity", "d", "x", "y", "z", "L")
    needed = ["case_id", "status", *features, target]
    missing = [
        c for c in needed if c not in header and not (c in DERIVED and DERIVED[c][0] in header)
    ]
    if missing:
        # a derived input (abs_dx) is missing as its source column (dx): name that one
        shown = [f"{DERIVED[c][0]} (for {c})" if c in DERIVED else c for c in missing]
        raise ValueError(f"{path}: missing columns {', '.join(shown)}")
    X, y, ids, pack, cols, lengths = [], [], [], [], {c: [] for c in extra if c in header}, []
    skipped = 0
    for line, row in lines:
        if None in row or None in row.values():  # DictReader's marks of a long/short row
            n = sum(v is not None for k, v in row.items() if k is not None)
            n += len(row.get(None) or ())
            raise ValueError(f"{path}: line {line} has {n} fields, the header {len(header)}")
        if row.get("status") != "ok":
            skipped += 1
            continue

        def value(col, row=row, line=line):
            src = col if col in row else DERIVED[col][0]
            v = _float(row[src])
            if not math.isfinite(v):
                raise ValueError(
                    f"{path}: line {line}: {src}={row[src]!r} is not a finite number"
                    " (a row with status ok needs every feature and the target)"
                )
            return v if col in row else DERIVED[col][1](v)

        xs = [value(c) for c in features]
        t = value(target)
        X.append(xs)
        y.append(t)
        ids.append(row["case_id"])
        pack.append(row.get("packing", ""))
        for c in cols:
            cols[c].append(_float(row[c]))
        if "L" in header:
            lengths.append(_float(row["L"]))
    if not X:
        raise ValueError(f"{path}: no usable row (status ok with all of {', '.join(needed[2:])})")
    if len(set(ids)) != len(ids):
        raise ValueError(f"{path}: duplicate case ids")
    length = 0.01
    if lengths:
        uniq = sorted({v for v in lengths if math.isfinite(v)})
        if len(uniq) != 1:
            raise ValueError(f"{path}: the cell side L must be one value, found {uniq[:5]}")
        length = uniq[0]
    return TrainingData(
        X=np.array(X, dtype=np.float64),
        y=np.array(y, dtype=np.float64),
        case_ids=tuple(ids),
        columns={c: np.array(v, dtype=np.float64) for c, v in cols.items()},
        packing=tuple(pack),
        feature_names=tuple(features),
        target_name=target,
        path=path,
        sha256=sha,
        n_rows=len(rows),
        n_skipped=skipped,
        length_scale=float(length),
    )
