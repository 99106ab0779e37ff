"""scikit-learn estimator: the study's network trained by Levenberg–Marquardt (trainlm)."""

from __future__ import annotations

import logging
import math
import numbers
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin

from ._lm import LMOptions, levenberg_marquardt
from ._mapping import (
    INPUT_RANGE,
    TARGET_RANGE,
    TARGET_TRANSFORMS,
    MinMaxMap,
    transform_target,
)
from ._model import DragModel, columns_by_name
from ._network import ACTIVATIONS, nguyen_widrow, output_range_problem, pack, unpack

__all__ = ["DragNetRegressor", "TrainingHistory", "group_split", "random_split"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class TrainingHistory:
    """Per-epoch record of a fit (index 0: the initial weights).

    MSEs are in the units of the transformed target (the drag share itself for
    ``target_transform="none"``, as MATLAB reports them); NaN for an empty set. ``grad`` is
    the norm of the gradient of the MSE in the mapped target space (that Levenberg–Marquardt
    works in and ``min_grad`` refers to).
    """

    epoch: np.ndarray
    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    mu: np.ndarray
    grad: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        """The arrays by name."""
        return {k: getattr(self, k) for k in ("epoch", "train", "val", "test", "mu", "grad")}


def random_split(
    n: int, ratios: Sequence[float], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random train/validation/test indices as MATLAB ``dividerand`` (sorted arrays).

    ``round(r_val n)`` validation and ``round(r_test n)`` test rows, the rest for training.
    """
    r = np.asarray(ratios, dtype=np.float64)
    if r.shape != (3,) or np.any(r < 0) or r.sum() <= 0 or r[0] <= 0:
        raise ValueError(f"split ratios must be 3 values >= 0 with train > 0, got {ratios}")
    r = r / r.sum()
    n_val, n_test = int(round(r[1] * n)), int(round(r[2] * n))
    n_train = n - n_val - n_test
    if n_train < 1:
        raise ValueError(f"{n} rows are too few for split ratios {tuple(ratios)}")
    perm = rng.permutation(n)
    return (
        np.sort(perm[:n_train]),
        np.sort(perm[n_train : n_train + n_val]),
        np.sort(perm[n_train + n_val :]),
    )


def group_split(
    groups: Sequence, ratios: Sequence[float], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random train/validation/test indices that keep every group in one set (sorted arrays).

    The groups, in a seeded random order, fill the validation set until it holds at least
    ``round(r_val n)`` rows, then the test set to ``round(r_test n)``; the rest train (as
    scikit-learn's ``GroupShuffleSplit``, sized in rows). For rows that are the same cell up
    to a symmetry (``dragnet.dataset.image_key``), so that none is tested on a copy of a
    training row.

    Parameters
    ----------
    groups : sequence of hashable
        Group label per row.
    ratios : sequence of 3 float
        Train, validation, test fractions.
    rng : numpy.random.Generator
    """
    r = np.asarray(ratios, dtype=np.float64)
    if r.shape != (3,) or np.any(r < 0) or r.sum() <= 0 or r[0] <= 0:
        raise ValueError(f"split ratios must be 3 values >= 0 with train > 0, got {ratios}")
    r = r / r.sum()
    ids: dict = {}
    label = np.array([ids.setdefault(g, len(ids)) for g in groups], dtype=np.int64)
    n = label.size
    want = (int(round(r[1] * n)), int(round(r[2] * n)))
    size = np.bincount(label, minlength=len(ids))
    where = np.zeros(len(ids), dtype=np.int64)  # 0 train, 1 validation, 2 test
    filled = [0, 0, 0]
    for g in rng.permutation(len(ids)):
        s = 1 if filled[1] < want[0] else 2 if filled[2] < want[1] else 0
        where[g] = s
        filled[s] += int(size[g])
    if filled[0] < 1:
        raise ValueError(
            f"{n} rows in {len(ids)} groups are too few for split ratios {tuple(ratios)}"
        )
    return tuple(np.flatnonzero(where[label] == s) for s in (0, 1, 2))


class DragNetRegressor(RegressorMixin, BaseEstimator):
    """Feed-forward network (default 7-20-20-1, tanh-tanh-logistic) trained as MATLAB trainlm.

    Parameters
    ----------
    hidden_layer_sizes : tuple of int
        Neurons per hidden layer.
    hidden_activation, output_activation : str
        ``tanh``, ``logistic`` or ``linear``.
    target_transform : {"none", "log"}
        Transform of the target before it is mapped to ``target_range``. ``"none"`` is the
        study's setting (MSE of the drag share); ``"log"`` fits the logarithm, i.e. relative
        errors.
    target_range : tuple of float
        Range the (transformed) target is mapped to; inside the logistic output's (0, 1).
    max_epochs, mu, mu_dec, mu_inc, mu_max, max_fail, min_grad : number
        Levenberg–Marquardt settings (defaults: trainlm's), see :class:`~._lm.LMOptions`.
    split_ratios : tuple of float
        Train, validation, test fractions of the random split (MATLAB dividerand).
    random_state : int or None
        Seed of the split and of the Nguyen–Widrow initial weights.
    feature_names : sequence of str, optional
        Names of the input columns (taken from a DataFrame's columns if not given).
    length_scale : float
        Cell side [m] that the offset inputs refer to; stored in the exported model.
    callback : callable, optional
        Called with an :class:`~._lm.EpochRecord` after every epoch.

    Attributes
    ----------
    weights_ : list of (W, b)
        Weights of the best validation epoch.
    history_ : TrainingHistory
    best_epoch_, n_epochs_ : int
    stop_reason_ : str
    train_idx_, val_idx_, test_idx_ : numpy.ndarray
        Row indices of the split.
    input_map_, target_map_ : MinMaxMap
    input_min_, input_max_ : numpy.ndarray
        Range of every input over the rows given to :meth:`fit`.
    feature_names_ : tuple of str
    n_features_in_ : int
    model_ : DragModel
        The fitted network as an inference model (used by :meth:`predict`).
    train_time_s_ : float
    """

    def __init__(
        self,
        hidden_layer_sizes=(20, 20),
        hidden_activation="tanh",
        output_activation="logistic",
        target_transform="none",
        target_range=TARGET_RANGE,
        max_epochs=1000,
        mu=1e-3,
        mu_dec=0.1,
        mu_inc=10.0,
        mu_max=1e10,
        max_fail=6,
        min_grad=1e-7,
        split_ratios=(0.70, 0.15, 0.15),
        random_state=0,
        feature_names=None,
        length_scale=0.01,
        callback=None,
    ):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.hidden_activation = hidden_activation
        self.output_activation = output_activation
        self.target_transform = target_transform
        self.target_range = target_range
        self.max_epochs = max_epochs
        self.mu = mu
        self.mu_dec = mu_dec
        self.mu_inc = mu_inc
        self.mu_max = mu_max
        self.max_fail = max_fail
        self.min_grad = min_grad
        self.split_ratios = split_ratios
        self.random_state = random_state
        self.feature_names = feature_names
        self.length_scale = length_scale
        self.callback = callback

    # ------------------------------------------------------------------ helpers
    def _check_params(self) -> tuple[int, ...]:
        """Check the parameters before a fit (clear errors); returns the hidden sizes."""

        def integer(v) -> bool:
            return isinstance(v, numbers.Integral) and not isinstance(v, bool)

        hs = self.hidden_layer_sizes
        if isinstance(hs, (str, bytes)) or np.ndim(hs) != 1 or len(hs) == 0:
            raise ValueError(
                f"hidden_layer_sizes must be a non-empty sequence of positive integers "
                f"(e.g. (20, 20)), got {hs!r}"
            )
        if not all(integer(h) and h >= 1 for h in hs):
            raise ValueError(f"hidden_layer_sizes must be positive integers, got {tuple(hs)}")
        for name in ("hidden_activation", "output_activation"):
            act = getattr(self, name)
            if act not in ACTIVATIONS:
                raise ValueError(f"{name} {act!r} is not one of {', '.join(ACTIVATIONS)}")
        for name, low in (("max_epochs", 0), ("max_fail", 1)):
            v = getattr(self, name)
            if not integer(v) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        rs = self.random_state
        if rs is not None and not (integer(rs) and rs >= 0):
            raise ValueError(f"random_state must be None or an integer >= 0, got {rs!r}")
        tr = tuple(self.target_range)
        if len(tr) != 2 or not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in tr):
            raise ValueError(f"target_range must be 2 finite numbers, got {self.target_range!r}")
        problem = output_range_problem(self.output_activation, float(tr[0]), float(tr[1]))
        if problem:
            raise ValueError(problem)
        ls = self.length_scale
        if not (isinstance(ls, numbers.Real) and math.isfinite(ls) and ls > 0):
            raise ValueError(f"length_scale must be a cell side > 0 in metres, got {ls!r}")
        return tuple(int(h) for h in hs)

    def _inputs(self, X, fitting: bool) -> np.ndarray:
        cols = getattr(X, "columns", None)
        if cols is not None and fitting and self.feature_names is not None:
            # named columns and named features: take them by name, never by position
            X = columns_by_name(X, self.feature_names, "named in feature_names")
        elif cols is not None and not fitting and hasattr(self, "feature_names_"):
            named = hasattr(self, "feature_names_in_") or self.feature_names is not None
            names = {str(c) for c in cols}
            # fitted on named columns: taking these by position would silently mix inputs
            if named or all(f in names for f in self.feature_names_):
                X = columns_by_name(X, self.feature_names_, "the model was fitted on")
        A = np.asarray(X, dtype=np.float64)
        if A.ndim != 2 or A.shape[0] == 0:
            raise ValueError(f"X must be a non-empty 2-D array (N, n_features), got {A.shape}")
        if fitting and not np.all(np.isfinite(A)):
            raise ValueError("X contains NaN or infinite values")
        return A

    def _options(self) -> LMOptions:
        return LMOptions(
            mu=float(self.mu),
            mu_dec=float(self.mu_dec),
            mu_inc=float(self.mu_inc),
            mu_max=float(self.mu_max),
            max_epochs=int(self.max_epochs),
            max_fail=int(self.max_fail),
            min_grad=float(self.min_grad),
        )

    # ------------------------------------------------------------------ fit
    def fit(self, X, y, split=None, groups=None):
        """Train on ``X`` ``(N, n_features)`` and ``y`` ``(N,)``; returns ``self``.

        Parameters
        ----------
        X : array-like or DataFrame
        y : array-like
        split : tuple of 3 index arrays, optional
            Explicit train, validation and test rows instead of the seeded random split
            (validation or test may be empty).
        groups : sequence of hashable, optional
            Group label per row: the seeded split keeps each group in one set
            (:func:`group_split`). Not with ``split``.
        """
        import torch

        from ._jacobian import TorchNet

        t0 = time.perf_counter()
        hidden = self._check_params()
        if hasattr(self, "feature_names_in_"):  # from an earlier fit on named columns
            del self.feature_names_in_
        A = self._inputs(X, fitting=True)
        t = np.asarray(y, dtype=np.float64).reshape(-1)
        if t.shape[0] != A.shape[0]:
            raise ValueError(f"X has {A.shape[0]} rows but y has {t.shape[0]}")
        if not np.all(np.isfinite(t)):
            raise ValueError("y contains NaN or infinite values")
        if self.target_transform not in TARGET_TRANSFORMS:
            raise ValueError(
                f"target_transform {self.target_transform!r} is not one of "
                f"{', '.join(TARGET_TRANSFORMS)}"
            )
        n, nf = A.shape
        cols = getattr(X, "columns", None)
        if self.feature_names is not None:
            names = tuple(str(s) for s in self.feature_names)
        elif cols is not None:
            names = tuple(str(c) for c in cols)
        else:
            names = tuple(f"x{i}" for i in range(nf))
        if len(names) != nf:
            raise ValueError(f"{len(names)} feature names for {nf} input columns")
        sizes = (nf, *hidden, 1)
        acts = (self.hidden_activation,) * len(hidden) + (self.output_activation,)
        opts = self._options()

        ss = np.random.SeedSequence(self.random_state)
        split_rng, init_rng = (np.random.default_rng(s) for s in ss.spawn(2))
        if split is not None and groups is not None:
            raise ValueError("give split or groups, not both")
        if groups is not None:
            groups = list(groups)
            if len(groups) != n:
                raise ValueError(f"{len(groups)} group labels for {n} rows")
            tr, va, te = group_split(groups, self.split_ratios, split_rng)
        elif split is None:
            tr, va, te = random_split(n, self.split_ratios, split_rng)
        else:
            tr, va, te = (np.sort(np.asarray(s, dtype=np.int64).reshape(-1)) for s in split)
            allidx = np.concatenate([tr, va, te])
            if (
                tr.size == 0
                or np.unique(allidx).size != allidx.size
                or np.any(allidx < 0)
                or (np.any(allidx >= n))
            ):
                raise ValueError("split must be 3 disjoint index arrays into X, train non-empty")

        z = transform_target(self.target_transform, t)
        imap = MinMaxMap.fit(A, *INPUT_RANGE)
        lo, hi = (float(v) for v in self.target_range)
        tmap = MinMaxMap.fit(z, lo, hi)
        gain = (hi - lo) / (tmap.xmax[0] - tmap.xmin[0]) if tmap.xmax[0] > tmap.xmin[0] else 1.0

        layers0 = nguyen_widrow(sizes, acts, init_rng)
        net = TorchNet(sizes, acts)
        xin = torch.from_numpy(imap.apply(A))
        tmapped = torch.from_numpy(tmap.apply(z))
        sets = {
            k: (xin[idx], tmapped[idx]) for k, idx in (("train", tr), ("val", va), ("test", te))
        }
        xt, tt = sets["train"]

        # Errors in the mapped target space (target in target_range): mu, min_grad and the
        # gradient then mean the same whatever the units of the target or its transform.
        # MSEs are reported in transformed-target units (MATLAB's), i.e. divided by gain^2.
        def res_jac(theta):
            out, jac = net.forward_jacobian(theta, xt)
            return out - tt, jac

        def res(theta):
            return net.forward(theta, xt) - tt

        def set_mse(name):
            xs, ts = sets[name]
            if xs.shape[0] == 0:
                return None

            def f(theta):
                e = net.forward(theta, xs) - ts
                return float(torch.mean(e * e))

            return f

        result = levenberg_marquardt(
            res_jac,
            res,
            pack(layers0),
            val_error=set_mse("val"),
            test_error=set_mse("test"),
            options=opts,
            callback=None if self.callback is None else _rescaled(self.callback, gain),
        )
        self.weights_ = unpack(result.x, sizes)
        hist = dict(result.history)
        for k in ("train", "val", "test"):
            hist[k] = hist[k] / gain**2
        self.history_ = TrainingHistory(**hist)
        self.error_scale_ = 1.0 / gain
        self.best_epoch_ = int(result.best_epoch)
        self.n_epochs_ = int(result.epochs)
        self.stop_reason_ = result.stop_reason
        self.train_idx_, self.val_idx_, self.test_idx_ = tr, va, te
        self.input_map_, self.target_map_ = imap, tmap
        self.input_min_, self.input_max_ = A.min(axis=0), A.max(axis=0)
        self.feature_names_ = names
        self.n_features_in_ = nf
        if cols is not None and self.feature_names is None:
            self.feature_names_in_ = np.array(names, dtype=object)
        self.layer_sizes_ = sizes
        self.activations_ = acts
        self.model_ = self.to_model()
        self.train_time_s_ = time.perf_counter() - t0
        log.info(
            "trained %s on %d rows: %d epochs, best %d (%s), %.1f s",
            "-".join(map(str, sizes)),
            n,
            self.n_epochs_,
            self.best_epoch_,
            self.stop_reason_,
            self.train_time_s_,
        )
        return self

    # ------------------------------------------------------------------ use
    def _check_fitted(self):
        if not hasattr(self, "weights_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this DragNetRegressor is not fitted yet; call fit first")

    def split_labels(self, n: int | None = None) -> np.ndarray:
        """Split code per training row: 0 train, 1 validation, 2 test (int8)."""
        self._check_fitted()
        n = n or int(self.train_idx_.size + self.val_idx_.size + self.test_idx_.size)
        lab = np.full(n, -1, dtype=np.int8)
        lab[self.train_idx_], lab[self.val_idx_], lab[self.test_idx_] = 0, 1, 2
        return lab

    def to_model(self, metadata: dict | None = None, case_ids: Sequence[str] | None = None):
        """The fitted network as a :class:`DragModel` (with ``case_ids`` of the fitted rows)."""
        self._check_fitted()
        split = None
        if case_ids is not None:
            case_ids = tuple(case_ids)
            n_fit = int(self.train_idx_.size + self.val_idx_.size + self.test_idx_.size)
            if len(case_ids) != n_fit:
                raise ValueError(
                    f"case_ids must have one entry per row of the fit's split ({n_fit}), "
                    f"got {len(case_ids)}"
                )
            split = self.split_labels(len(case_ids))
            if np.any(split < 0):
                raise ValueError("case_ids must have one entry per row given to fit")
        return DragModel(
            feature_names=self.feature_names_,
            layers=tuple(self.weights_),
            activations=self.activations_,
            input_map=self.input_map_,
            target_map=self.target_map_,
            target_transform=self.target_transform,
            input_min=self.input_min_,
            input_max=self.input_max_,
            length_scale=float(self.length_scale),
            metadata=dict(metadata or {}),
            case_ids=case_ids,
            split=split,
            history=self.history_.as_dict(),
        )

    def predict(self, X) -> np.ndarray:
        """Predicted target ``(N,)`` (exactly what the exported :class:`DragModel` gives)."""
        self._check_fitted()
        return self.model_.predict(self._inputs(X, fitting=False))


def _rescaled(callback, gain):
    """``callback`` seeing the epoch MSEs in transformed-target units, as ``history_`` does."""
    from dataclasses import replace

    def cb(rec):
        g2 = gain**2
        return callback(replace(rec, train=rec.train / g2, val=rec.val / g2, test=rec.test / g2))

    return cb
