"""Train a drag model on a dataset CSV and record its provenance and metrics (CLI and scripts)."""

from __future__ import annotations

import datetime as _dt
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ._data import FEATURES, TrainingData, case_ids_sha256, read_training_csv
from ._evaluate import Evaluation, evaluate_model
from ._model import FORMAT_VERSION, DragModel

__all__ = ["TrainedModel", "train_from_csv", "orbits", "MIN_ROWS", "SPLITS"]

log = logging.getLogger(__name__)

#: Fewest usable rows for a 70/15/15 split with at least 2 validation and 2 test rows.
MIN_ROWS = 10
#: Kinds of train/validation/test split of :func:`train_from_csv`.
SPLITS = ("random", "orbit")


def orbits(data: TrainingData) -> list[tuple]:
    """Orbit label per row: the rows of cells that a symmetry takes onto each other share one.

    The smallest :func:`dragnet.dataset.image_key` over the row's images under the maps of
    the cell problem (the same for every cell of an orbit). Needs the columns d, x, y, z.
    """
    from dragnet.dataset._symmetry import TRANSFORMS, image_key

    missing = [c for c in ("d", "x", "y", "z") if c not in data.columns]
    if missing:
        raise ValueError(f"{data.path}: split='orbit' needs the columns {', '.join(missing)}")
    cols = {c: data.columns[c] for c in ("d", "x", "y", "z")}
    side = data.length_scale
    out = []
    for i, pk in enumerate(data.packing):
        row = {"packing": pk, **{c: float(v[i]) for c, v in cols.items()}, "L": side}
        out.append(min(image_key(row, t) for t in (None, *TRANSFORMS)))
    return out


@dataclass(frozen=True, eq=False)
class TrainedModel:
    """Outcome of :func:`train_from_csv`."""

    model: DragModel
    estimator: object
    data: TrainingData
    evaluation: Evaluation
    seconds: float


def _versions() -> dict:
    import numpy
    import sklearn
    import torch

    import dragnet

    return {
        "dragnet": dragnet.__version__,
        "numpy": numpy.__version__,
        "torch": torch.__version__,
        "sklearn": sklearn.__version__,
    }


def train_from_csv(
    data_path,
    *,
    features: Sequence[str] = FEATURES,
    seed: int = 0,
    max_epochs: int = 1000,
    target_transform: str = "log",
    callback: Callable | None = None,
    split: str = "random",
    **params,
) -> TrainedModel:
    """Train the network on the ``ok`` rows of a dataset CSV.

    Parameters
    ----------
    data_path : path
        Consolidated dataset CSV (:mod:`dragnet.dataset` schema).
    features : sequence of str
        Input columns (the study's 7 by default; any number is accepted).
    seed : int
        Seed of the split and the initial weights.
    max_epochs : int
        Levenberg–Marquardt epochs at most.
    target_transform : {"log", "none"}
        ``"none"`` is the study's setting.
    callback : callable, optional
        Per-epoch :class:`~dragnet.ann._lm.EpochRecord` callback.
    split : {"random", "orbit"}
        ``"random"``: rows split at random (MATLAB dividerand, the study's). ``"orbit"``: the
        cells that the symmetries of the cell problem take onto each other (the x <-> z swap
        and the flow-reversed mirror image in y = L/2: :func:`dragnet.dataset.image_key`)
        stay in one set (:func:`~dragnet.ann.group_split`), so that no test or validation row
        is the image of a training row (an image has the same drag, and with the offset
        magnitudes as inputs the y image has the same inputs too). Needs the columns
        ``d``, ``x``, ``y``, ``z``.
    **params
        Further :class:`~dragnet.ann.DragNetRegressor` parameters.

    Returns
    -------
    TrainedModel
        The model (with metadata: data hash, rows trained on, split, metrics, versions), the
        fitted estimator, the data and the evaluation on the model's split.
    """
    from ._estimator import DragNetRegressor

    t0 = time.perf_counter()
    data = read_training_csv(data_path, features=features)
    dropped = []
    if target_transform == "log" and np.any(~(data.y > 0)):
        # A few placements in the near-stagnant corners by the contacts of the skeleton (the
        # Moffatt eddies) carry a tiny negative drag (|F| ~ 1e-6 dP L^2, both force
        # estimates agree); the log target cannot hold them. They are left out of training
        # and listed in the model's metadata; a DEM particle there gets a tiny positive drag.
        pos = data.y > 0
        dropped = [data.case_ids[i] for i in np.flatnonzero(~pos)]
        log.warning(
            "%s: %d rows with drag <= 0 left out (log target): %s",
            data.path,
            len(dropped),
            ", ".join(dropped[:5]) + (" ..." if len(dropped) > 5 else ""),
        )
        data = data.rows(pos)
    if data.y.size < MIN_ROWS:
        raise ValueError(
            f"{data.path}: {data.y.size} usable rows; training needs at least {MIN_ROWS}"
        )
    est = DragNetRegressor(
        target_transform=target_transform,
        max_epochs=max_epochs,
        random_state=seed,
        feature_names=data.feature_names,
        length_scale=data.length_scale,
        callback=callback,
        **params,
    )
    if split not in SPLITS:
        raise ValueError(f"split={split!r} is not one of {SPLITS}")
    est.fit(data.X, data.y, groups=orbits(data) if split == "orbit" else None)
    seconds = time.perf_counter() - t0
    model = est.to_model(case_ids=data.case_ids)
    evaluation = evaluate_model(model, data)
    hp = {k: v for k, v in est.get_params().items() if k != "callback"}
    split_ids = {
        name: [data.case_ids[i] for i in idx]
        for name, idx in (("train", est.train_idx_), ("val", est.val_idx_), ("test", est.test_idx_))
    }
    meta = {
        "format_version": FORMAT_VERSION,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "versions": _versions(),
        "data": {
            "path": str(data_path),
            "sha256": data.sha256,
            "n_rows_file": data.n_rows,
            "n_rows_used": int(data.y.size),
            "n_rows_skipped": data.n_skipped,
            "nonpositive_target_left_out": dropped,
            "case_ids_sha256": data.case_ids_sha256,
            "target": data.target_name,
            "packings": sorted(set(data.packing)),
        },
        "split": {
            name: {"n": len(ids), "case_ids_sha256": case_ids_sha256(ids)}
            for name, ids in split_ids.items()
        },
        "params": hp,
        "training": {
            "algorithm": "Levenberg-Marquardt (MATLAB trainlm)",
            "epochs": est.n_epochs_,
            "best_epoch": est.best_epoch_,
            "stop_reason": est.stop_reason_,
            "best_val_mse": float(est.history_.val[est.best_epoch_]),
            "train_time_s": seconds,
            "mse_units": "transformed target" if target_transform != "none" else "drag share",
            "split": split,
        },
        "metrics": evaluation.as_dict(),
    }
    model = est.to_model(metadata=meta, case_ids=data.case_ids)
    return TrainedModel(model, est, data, evaluation, seconds)
