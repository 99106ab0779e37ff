"""Levenberg–Marquardt with validation early stopping, as MATLAB's ``trainlm``.

One epoch (``trainlm``, with the Jacobian terms scaled by the number of errors ``Q``)::

    jj = J'J / Q,  je = J'e / Q,  gradient = ||2 je||          (gradient of the MSE)
    loop while mu <= mu_max:
        solve (jj + mu I) dx = -je;  x2 = x + dx
        if mse(x2) < mse(x):  accept x2, mu = max(mu * mu_dec, 1e-20), stop the loop
        else:                 mu = mu * mu_inc
    validation: a new best (strictly lower) resets the fail count and stores x;
                a strictly higher value counts one fail; a tie does neither (MATLAB)

Before each epoch training stops, in this order, when the MSE reaches ``goal``, the epoch count
reaches ``max_epochs``, the gradient falls to ``min_grad``, ``mu`` reaches ``mu_max`` (no step
lowered the error) or the fail count reaches ``max_fail``. With a validation function the
result holds the weights of the best validation epoch; without one, the last weights.

The functions work on float64 torch tensors; torch is imported inside them only.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["LMOptions", "LMResult", "EpochRecord", "lm_step", "levenberg_marquardt"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LMOptions:
    """Settings of :func:`levenberg_marquardt` (defaults: MATLAB ``trainlm``)."""

    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    max_epochs: int = 1000
    max_fail: int = 6
    min_grad: float = 1e-7
    goal: float = 0.0

    def __post_init__(self):
        checks = (
            ("mu", self.mu > 0, "> 0"),
            ("mu_dec", 0 < self.mu_dec < 1, "in (0, 1)"),
            ("mu_inc", self.mu_inc > 1, "> 1"),
            ("mu_max", self.mu_max > self.mu, "> mu"),
            ("max_epochs", self.max_epochs >= 0, ">= 0"),
            ("max_fail", self.max_fail >= 1, ">= 1"),
            ("min_grad", self.min_grad >= 0, ">= 0"),
            ("goal", self.goal >= 0, ">= 0"),
        )
        for name, ok, rule in checks:
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)} must be {rule}")


@dataclass(frozen=True)
class EpochRecord:
    """The state after one epoch (epoch 0: the initial weights), passed to the callback."""

    epoch: int
    train: float
    val: float
    test: float
    mu: float
    grad: float
    best_epoch: int
    fails: int
    seconds: float


@dataclass(frozen=True, eq=False)
class LMResult:
    """Outcome of :func:`levenberg_marquardt`.

    Attributes
    ----------
    x : numpy.ndarray
        Best parameters (best validation epoch, or the last without validation).
    x_last : numpy.ndarray
        Parameters of the last epoch.
    best_epoch, epochs : int
        Epoch of ``x`` and number of epochs run.
    stop_reason : str
        ``goal``, ``max_epochs``, ``min_grad``, ``mu_max`` or ``validation``.
    history : dict of str to numpy.ndarray
        Per epoch (0 = initial): ``epoch``, ``train``, ``val``, ``test`` (MSE; NaN without that
        set), ``mu`` (the value used for the next step) and ``grad`` (norm of the MSE gradient).
    seconds : float
        Wall time.
    """

    x: np.ndarray
    x_last: np.ndarray
    best_epoch: int
    epochs: int
    stop_reason: str
    history: dict
    seconds: float


def lm_step(jac, err, mu: float):
    """One Levenberg–Marquardt step: ``dx`` with ``(J'J/Q + mu I) dx = -J'e/Q``, ``Q = len(e)``.

    ``jac`` ``(Q, P)`` and ``err`` ``(Q,)`` are float64 tensors. Returns ``dx``, or ``None`` if
    the system cannot be solved.
    """
    import torch

    q = err.shape[0]
    jj = jac.T @ jac / q
    je = jac.T @ err / q
    return _solve(jj, je, mu, torch)


def _solve(jj, je, mu, torch):
    a = jj + mu * torch.eye(jj.shape[0], dtype=jj.dtype, device=jj.device)
    chol, info = torch.linalg.cholesky_ex(a)
    if int(info) == 0:
        dx = torch.cholesky_solve(-je[:, None], chol)[:, 0]
    else:
        try:
            dx = torch.linalg.solve(a, -je)
        except RuntimeError:
            return None
    return dx if bool(torch.all(torch.isfinite(dx))) else None


def levenberg_marquardt(
    residual_jacobian: Callable,
    residuals: Callable,
    x0,
    *,
    val_error: Callable | None = None,
    test_error: Callable | None = None,
    options: LMOptions | None = None,
    callback: Callable[[EpochRecord], None] | None = None,
) -> LMResult:
    """Minimise the mean of ``residuals(x)**2`` by Levenberg–Marquardt (MATLAB ``trainlm``).

    Parameters
    ----------
    residual_jacobian : callable
        ``x -> (e, J)``: training residuals ``(Q,)`` and their Jacobian ``(Q, P)``.
    residuals : callable
        ``x -> e``: training residuals only (for trial steps).
    x0 : tensor or array
        Initial parameters ``(P,)``.
    val_error, test_error : callable, optional
        ``x -> float``: validation and test MSE. Early stopping uses ``val_error``.
    options : LMOptions, optional
        Settings (default: trainlm's).
    callback : callable, optional
        Called with an :class:`EpochRecord` after every epoch (and for epoch 0).
    """
    import torch

    opt = options or LMOptions()
    t0 = time.perf_counter()
    x = torch.as_tensor(np.asarray(x0, dtype=np.float64)).clone()
    nan = float("nan")

    def mse(e) -> float:
        return float(torch.mean(e * e))

    def evaluate(x):
        e, jac = residual_jacobian(x)
        q = e.shape[0]
        jj = jac.T @ jac / q
        je = jac.T @ e / q
        return mse(e), jj, je, 2.0 * float(torch.linalg.norm(je))

    perf, jj, je, grad = evaluate(x)
    vperf = val_error(x) if val_error else nan
    tperf = test_error(x) if test_error else nan
    mu = float(opt.mu)
    best_x, best_v, best_epoch, fails = x.clone(), vperf, 0, 0
    hist = {k: [] for k in ("epoch", "train", "val", "test", "mu", "grad")}
    epoch = 0
    while True:
        for k, v in zip(hist, (epoch, perf, vperf, tperf, mu, grad), strict=True):
            hist[k].append(float(v))
        if callback is not None:
            callback(
                EpochRecord(
                    epoch, perf, vperf, tperf, mu, grad, best_epoch, fails, time.perf_counter() - t0
                )
            )
        if perf <= opt.goal:
            reason = "goal"
        elif epoch >= opt.max_epochs:
            reason = "max_epochs"
        elif grad <= opt.min_grad:
            reason = "min_grad"
        elif mu >= opt.mu_max:
            reason = "mu_max"
        elif val_error is not None and fails >= opt.max_fail:
            reason = "validation"
        else:
            reason = None
        if reason is not None:
            break
        accepted = False
        while mu <= opt.mu_max:
            dx = _solve(jj, je, mu, torch)
            if dx is not None:
                x2 = x + dx
                perf2 = mse(residuals(x2))
                if perf2 < perf:  # NaN compares False: rejected
                    x = x2
                    mu = max(mu * opt.mu_dec, 1e-20)
                    accepted = True
                    break
            mu *= opt.mu_inc
        epoch += 1
        if accepted:
            perf, jj, je, grad = evaluate(x)
            if val_error:
                vperf = val_error(x)
            if test_error:
                tperf = test_error(x)
        if val_error is not None:
            if vperf < best_v:
                best_x, best_v, best_epoch, fails = x.clone(), vperf, epoch, 0
            elif vperf > best_v:
                fails += 1
        else:
            best_x, best_epoch = x, epoch
    seconds = time.perf_counter() - t0
    log.info(
        "LM stopped (%s) after %d epochs, best epoch %d, %.1f s", reason, epoch, best_epoch, seconds
    )
    return LMResult(
        x=best_x.numpy().copy(),
        x_last=x.numpy().copy(),
        best_epoch=best_epoch,
        epochs=epoch,
        stop_reason=reason,
        history={k: np.asarray(v) for k, v in hist.items()},
        seconds=seconds,
    )
