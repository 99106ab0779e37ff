"""Accuracy of a drag model beside CGM-V and CGM-S: MSE, RMSE, R² and relative error by d/D.

The predictors compared on each set of rows are the network, CGM-V (the ``cgm_v`` column taken
as the prediction of ``fem_drag``) and CGM-S (``cgm_s``). The sets are the model's own split
(``train``, ``val``, ``test``, from the case ids stored in the model), ``left_out`` (the rows
training set aside because a log-target model cannot fit a drag <= 0: the model's
``metadata["data"]["nonpositive_target_left_out"]``), ``unseen`` (other rows of the data the
model was not trained on, e.g. after the dataset grew), ``all`` (every row but the left-out
ones), and every extra dataset by name.

Relative error ``|pred - fem| / |fem|`` is summarised (median, p90, max) in fixed d/D bands
:data:`BAND_EDGES`, ``[lo, hi)`` with the last band closed. Fixed edges (rather than quantiles)
keep the bands comparable between datasets and models; they separate the size ratios of
Table 5.1 (BCC 0.012–0.18, FCC 0.014–0.16, SC 0.02–0.72) into the tiny particles that RMSE
hides, the small ones and the SC-only large ones. Empty bands are left out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "BAND_EDGES",
    "PREDICTORS",
    "Metrics",
    "BandStats",
    "SetEvaluation",
    "Evaluation",
    "regression_metrics",
    "relative_error",
    "relative_error_bands",
    "evaluate_model",
]

#: d/D band edges of the relative-error summary.
BAND_EDGES = (0.0, 0.025, 0.05, 0.1, 0.2, 0.4, 1.0)
#: The predictors compared.
PREDICTORS = ("network", "cgm_v", "cgm_s")


@dataclass(frozen=True)
class Metrics:
    """Regression metrics of one predictor on one set (NaN when undefined)."""

    n: int
    mse: float
    rmse: float
    r2: float


@dataclass(frozen=True)
class BandStats:
    """Relative error of one predictor in one d/D band ``[lo, hi)``."""

    lo: float
    hi: float
    n: int
    median: float
    p90: float
    max: float


@dataclass(frozen=True, eq=False)
class SetEvaluation:
    """Metrics and relative-error bands of every predictor on one set of rows."""

    name: str
    n: int
    metrics: dict  # predictor -> Metrics
    bands: dict  # predictor -> tuple[BandStats, ...]
    y_true: np.ndarray
    predictions: dict  # predictor -> np.ndarray
    d_over_D: np.ndarray

    def as_dict(self) -> dict:
        """JSON-compatible summary (no per-row arrays)."""
        return {
            "n": self.n,
            "metrics": {k: asdict(v) for k, v in self.metrics.items()},
            "relative_error_bands": {k: [asdict(b) for b in v] for k, v in self.bands.items()},
        }


@dataclass(frozen=True, eq=False)
class Evaluation:
    """:class:`SetEvaluation` per set name, in report order."""

    sets: dict
    band_edges: tuple[float, ...] = BAND_EDGES

    def as_dict(self) -> dict:
        """JSON-compatible summary."""
        return {
            "band_edges": list(self.band_edges),
            "sets": {k: v.as_dict() for k, v in self.sets.items()},
        }

    def table(self) -> str:
        """Human-readable report: metrics per set and predictor, then network bands."""
        w = max([10, *(len(k) for k in self.sets)])
        lines = [f"{'set':{w}s} {'n':>5s} {'predictor':9s} {'MSE':>10s} {'RMSE':>10s} {'R2':>9s}"]
        for name, s in self.sets.items():
            for p, m in s.metrics.items():
                lines.append(
                    f"{name:{w}s} {m.n:5d} {p:9s} {m.mse:10.3e} {m.rmse:10.3e} {m.r2:9.5f}"
                )
        lines.append("relative error |pred - fem| / fem by d/D band (network | CGM-V | CGM-S):")
        for name, s in self.sets.items():
            for i, b in enumerate(s.bands["network"]):
                v = s.bands["cgm_v"][i]
                c = s.bands["cgm_s"][i]
                lines.append(
                    f"  {name:{w}s} d/D [{b.lo:.3f}, {b.hi:.3f}) n={b.n:4d}  median "
                    f"{100 * b.median:7.3f}% p90 {100 * b.p90:7.3f}% max {100 * b.max:8.3f}%"
                    f"  | median {100 * v.median:6.1f}% | median {100 * c.median:6.1f}%"
                )
        return "\n".join(lines)


def regression_metrics(y_true, y_pred) -> Metrics:
    """MSE, RMSE and R² (``1 - SS_res / SS_tot``; NaN for fewer than 2 rows or no spread)."""
    t = np.asarray(y_true, dtype=np.float64)
    p = np.asarray(y_pred, dtype=np.float64)
    n = int(t.size)
    if n == 0:
        return Metrics(0, float("nan"), float("nan"), float("nan"))
    res = float(np.sum((t - p) ** 2))
    tot = float(np.sum((t - t.mean()) ** 2))
    mse = res / n
    r2 = 1.0 - res / tot if n >= 2 and tot > 0 else float("nan")
    return Metrics(n, mse, float(np.sqrt(mse)), r2)


def relative_error(y_true, y_pred) -> np.ndarray:
    """``|pred - true| / |true|``."""
    t = np.asarray(y_true, dtype=np.float64)
    return np.abs(np.asarray(y_pred, dtype=np.float64) - t) / np.abs(t)


def _band_index(d_over_D, edges) -> np.ndarray:
    e = np.asarray(edges, dtype=np.float64)
    idx = np.searchsorted(e, np.asarray(d_over_D, dtype=np.float64), side="right") - 1
    idx[np.asarray(d_over_D) == e[-1]] = len(e) - 2  # last band closed
    return idx


def relative_error_bands(
    y_true, y_pred, d_over_D, edges: Sequence[float] = BAND_EDGES
) -> tuple[BandStats, ...]:
    """Median, p90 and max relative error in each non-empty d/D band."""
    rel = relative_error(y_true, y_pred)
    idx = _band_index(d_over_D, edges)
    out = []
    for k in range(len(edges) - 1):
        r = rel[idx == k]
        if r.size:
            out.append(
                BandStats(
                    float(edges[k]),
                    float(edges[k + 1]),
                    int(r.size),
                    float(np.median(r)),
                    float(np.quantile(r, 0.9)),
                    float(r.max()),
                )
            )
    return tuple(out)


def _set_eval(name, y, preds, dod, edges) -> SetEvaluation:
    return SetEvaluation(
        name=name,
        n=int(y.size),
        metrics={k: regression_metrics(y, p) for k, p in preds.items()},
        bands={k: relative_error_bands(y, p, dod, edges) for k, p in preds.items()},
        y_true=y,
        predictions=preds,
        d_over_D=dod,
    )


def _predictions(model, data):
    cols = data.columns
    if not math.isclose(data.length_scale, model.length_scale, rel_tol=1e-9):
        # the offset inputs are lengths in the model's cell side: another L would feed it
        # inputs on another scale without any sign of it
        raise ValueError(
            f"{data.path}: cell side L = {data.length_scale:g} m, but the model's offsets refer "
            f"to L = {model.length_scale:g} m"
        )
    missing = [c for c in ("cgm_v", "cgm_s", "d_over_D") if c not in cols]
    if missing:
        raise ValueError(f"{data.path}: missing columns {', '.join(missing)} for the evaluation")
    out = {"network": model.predict(data.X), "cgm_v": cols["cgm_v"], "cgm_s": cols["cgm_s"]}
    # the Faxén baseline (dragnet.faxen) when the dataset carries it
    if "faxen" in cols and np.all(np.isfinite(cols["faxen"])):
        out["faxen"] = cols["faxen"]
    return out


def evaluate_model(
    model,
    data,
    extra: Mapping[str, object] | None = None,
    band_edges: Sequence[float] = BAND_EDGES,
) -> Evaluation:
    """Evaluate ``model`` (a :class:`~dragnet.ann.DragModel`) on ``data`` and ``extra`` sets.

    Parameters
    ----------
    model : DragModel
        Its ``case_ids`` and ``split`` define the ``train``, ``val`` and ``test`` sets.
    data : TrainingData
        Rows read with the model's feature names (:func:`~dragnet.ann.read_training_csv`).
    extra : mapping of str to TrainingData, optional
        Further datasets, each evaluated as a whole under its name and, when it holds more
        than one packing, per packing under ``"name:SC"``, ``"name:BCC"``, ``"name:FCC"``.
    band_edges : sequence of float
        d/D band edges.
    """
    preds = _predictions(model, data)
    y, dod = data.y, data.columns["d_over_D"]
    sets = {}
    codes = np.full(y.size, -1, dtype=np.int8)
    if model.case_ids is not None:
        where = {c: i for i, c in enumerate(data.case_ids)}
        for cid, code in zip(model.case_ids, model.split, strict=True):
            i = where.get(cid)
            if i is not None:
                codes[i] = code

    def sub(name, m):
        return _set_eval(name, y[m], {k: v[m] for k, v in preds.items()}, dod[m], band_edges)

    # rows training set aside (drag <= 0 under a log target): reported apart, not as unseen
    left_ids = set((model.metadata.get("data") or {}).get("nonpositive_target_left_out") or ())
    left = np.array([c in left_ids for c in data.case_ids], dtype=bool)
    for code, name in enumerate(("train", "val", "test")):
        if np.any(codes == code):
            sets[name] = sub(name, codes == code)
    if np.any(left):
        sets["left_out"] = sub("left_out", left)
    unseen = (codes < 0) & ~left
    if np.any(unseen) and not np.all(codes < 0):
        sets["unseen"] = sub("unseen", unseen)
    sets["all"] = sub("all", ~left) if np.any(left) else _set_eval("all", y, preds, dod, band_edges)
    for name, d in (extra or {}).items():
        p = _predictions(model, d)
        sets[name] = _set_eval(name, d.y, p, d.columns["d_over_D"], band_edges)
        # per packing too: a mixed set's R² can hide one packing that the network misses
        packs = np.asarray(d.packing)
        kinds = [k for k in ("SC", "BCC", "FCC") if np.any(packs == k)]
        if len(kinds) > 1:
            for k in kinds:
                m = packs == k
                sets[f"{name}:{k}"] = _set_eval(
                    f"{name}:{k}",
                    d.y[m],
                    {q: v[m] for q, v in p.items()},
                    d.columns["d_over_D"][m],
                    band_edges,
                )
    return Evaluation(sets=sets, band_edges=tuple(float(e) for e in band_edges))
