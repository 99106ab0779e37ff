"""The 7-20-20-1 Levenberg–Marquardt drag network (Section 5.4.2 of the study).

- :class:`DragModel` / :func:`load_model`: the trained drag law for inference (numpy only), read
  from a versioned ``.npz`` file; ``load_model()`` loads the default model shipped in
  ``dragnet/ann/models/default.npz``.
- :class:`DragNetRegressor`: scikit-learn estimator, 7-20-20-1 tanh-tanh-logistic trained by
  :func:`levenberg_marquardt` (MATLAB trainlm: mu 1e-3, x0.1 / x10 up to 1e10, validation
  early stopping after 6 fails, min_grad 1e-7, 1000 epochs), Nguyen–Widrow initialisation,
  seeded 70/15/15 split, float64 in torch with an exact Jacobian.
- :func:`train_from_csv`: train on a dataset CSV and record provenance and metrics;
  :func:`evaluate_model`: MSE, RMSE, R² and relative error by d/D band beside CGM-V and CGM-S;
  :func:`plot_parity`, :func:`plot_training_curve`, :func:`plot_band_errors`: figures.
- :class:`MinMaxMap`: mapminmax-style input and target maps.

Importing this package is cheap: no torch (imported only by the training functions) and not
even numpy until a name is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dragnet._lazy import attach

if TYPE_CHECKING:  # pragma: no cover - for linters and type checkers
    from ._data import FEATURES, STUDY_FEATURES, TARGET, TrainingData, read_training_csv
    from ._estimator import DragNetRegressor, TrainingHistory, group_split, random_split
    from ._evaluate import (
        BAND_EDGES,
        BandStats,
        Evaluation,
        Metrics,
        SetEvaluation,
        evaluate_model,
        regression_metrics,
        relative_error,
        relative_error_bands,
    )
    from ._figures import plot_band_errors, plot_parity, plot_training_curve
    from ._lm import EpochRecord, LMOptions, LMResult, levenberg_marquardt, lm_step
    from ._mapping import (
        INPUT_RANGE,
        TARGET_RANGE,
        TARGET_TRANSFORMS,
        MinMaxMap,
        inverse_transform_target,
        transform_target,
    )
    from ._model import (
        FORMAT_VERSION,
        DragModel,
        ModelFileError,
        default_model_path,
        load_model,
    )
    from ._network import forward, nguyen_widrow
    from ._training import TrainedModel, train_from_csv

__all__ = [
    "BAND_EDGES",
    "FEATURES",
    "STUDY_FEATURES",
    "FORMAT_VERSION",
    "INPUT_RANGE",
    "TARGET",
    "TARGET_RANGE",
    "TARGET_TRANSFORMS",
    "BandStats",
    "DragModel",
    "DragNetRegressor",
    "EpochRecord",
    "Evaluation",
    "LMOptions",
    "LMResult",
    "Metrics",
    "MinMaxMap",
    "ModelFileError",
    "SetEvaluation",
    "TrainedModel",
    "TrainingData",
    "TrainingHistory",
    "default_model_path",
    "evaluate_model",
    "forward",
    "group_split",
    "inverse_transform_target",
    "levenberg_marquardt",
    "lm_step",
    "load_model",
    "nguyen_widrow",
    "plot_band_errors",
    "plot_parity",
    "plot_training_curve",
    "random_split",
    "read_training_csv",
    "regression_metrics",
    "relative_error",
    "relative_error_bands",
    "train_from_csv",
    "transform_target",
]

_WHERE = {
    **dict.fromkeys(
        (
            "INPUT_RANGE",
            "TARGET_RANGE",
            "TARGET_TRANSFORMS",
            "MinMaxMap",
            "inverse_transform_target",
            "transform_target",
        ),
        "_mapping",
    ),
    **dict.fromkeys(
        ("FORMAT_VERSION", "DragModel", "ModelFileError", "default_model_path", "load_model"),
        "_model",
    ),
    **dict.fromkeys(("forward", "nguyen_widrow"), "_network"),
    **dict.fromkeys(
        ("FEATURES", "STUDY_FEATURES", "TARGET", "TrainingData", "read_training_csv"), "_data"
    ),
    **dict.fromkeys(
        ("DragNetRegressor", "TrainingHistory", "group_split", "random_split"), "_estimator"
    ),
    **dict.fromkeys(
        (
            "BAND_EDGES",
            "BandStats",
            "Evaluation",
            "Metrics",
            "SetEvaluation",
            "evaluate_model",
            "regression_metrics",
            "relative_error",
            "relative_error_bands",
        ),
        "_evaluate",
    ),
    **dict.fromkeys(("plot_band_errors", "plot_parity", "plot_training_curve"), "_figures"),
    **dict.fromkeys(
        ("EpochRecord", "LMOptions", "LMResult", "levenberg_marquardt", "lm_step"), "_lm"
    ),
    **dict.fromkeys(("TrainedModel", "train_from_csv"), "_training"),
}


__getattr__, __dir__ = attach(__name__, _WHERE, __all__)
