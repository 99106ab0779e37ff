"""mapminmax-style linear maps of the inputs and the target, and the optional target transform.

Conventions (chosen here, stored in every model file):

- Inputs are mapped column by column to ``[-1, 1]`` (MATLAB ``mapminmax``) from the minimum and
  maximum seen in training. A constant column gets gain 1 and is mapped to the middle of the
  range (MATLAB also uses gain 1 for constant rows), so an input that differs from the constant
  still moves the network input, by its raw difference.
- The target is first transformed (``"none"``, the study's setting, or ``"log"``: natural
  logarithm, which weights every particle size alike in the MSE and is what meets the
  relative-error target for the smallest particles), then mapped to ``[0.1, 0.9]``: the range of
  the logistic output with a margin of 0.1 on each side. The logistic function reaches 0 and 1
  only at infinite net input, so targets mapped to ``[0, 1]`` would pull the output weights
  without bound for the smallest and largest training targets; a margin keeps the output
  neuron in its active region. Predictions are bounded by the inverse map of ``(0, 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "INPUT_RANGE",
    "TARGET_RANGE",
    "TARGET_TRANSFORMS",
    "MinMaxMap",
    "transform_target",
    "inverse_transform_target",
]

#: Range the inputs are mapped to (mapminmax's default).
INPUT_RANGE = (-1.0, 1.0)
#: Range the (transformed) target is mapped to: inside the logistic output's (0, 1).
TARGET_RANGE = (0.1, 0.9)
#: Target transforms: ``"none"`` (the study) and ``"log"`` (natural log, targets must be > 0).
TARGET_TRANSFORMS = ("none", "log")


@dataclass(frozen=True, eq=False)
class MinMaxMap:
    """Column-wise linear map ``y = ymin + gain * (x - xmin)`` of ``[xmin, xmax]`` to a range.

    Attributes
    ----------
    xmin, xmax : numpy.ndarray
        Per-column minimum and maximum of the data the map was fitted to, shape ``(n,)``.
    ymin, ymax : float
        The range the columns are mapped to.
    """

    xmin: np.ndarray
    xmax: np.ndarray
    ymin: float = INPUT_RANGE[0]
    ymax: float = INPUT_RANGE[1]

    def __post_init__(self):
        xmin = np.array(self.xmin, dtype=np.float64).reshape(-1)
        xmax = np.array(self.xmax, dtype=np.float64).reshape(-1)
        if xmin.shape != xmax.shape:
            raise ValueError(f"xmin and xmax differ in shape: {xmin.shape} vs {xmax.shape}")
        if not (np.all(np.isfinite(xmin)) and np.all(np.isfinite(xmax))):
            raise ValueError("xmin and xmax must be finite")
        if np.any(xmax < xmin):
            raise ValueError("xmax must be >= xmin in every column")
        if not (np.isfinite(self.ymin) and np.isfinite(self.ymax) and self.ymax > self.ymin):
            raise ValueError(f"bad output range [{self.ymin}, {self.ymax}]")
        xmin.flags.writeable = False
        xmax.flags.writeable = False
        object.__setattr__(self, "xmin", xmin)
        object.__setattr__(self, "xmax", xmax)
        object.__setattr__(self, "ymin", float(self.ymin))
        object.__setattr__(self, "ymax", float(self.ymax))

    @classmethod
    def fit(cls, x, ymin: float = INPUT_RANGE[0], ymax: float = INPUT_RANGE[1]) -> MinMaxMap:
        """The map of the columns of ``x`` (shape ``(N, n)`` or ``(N,)``) to ``[ymin, ymax]``."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            x = x[:, None]
        if x.ndim != 2 or x.shape[0] == 0:
            raise ValueError(f"need a non-empty (N, n) array, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("data contain NaN or infinite values")
        return cls(x.min(axis=0), x.max(axis=0), ymin, ymax)

    @property
    def n(self) -> int:
        """Number of columns."""
        return int(self.xmin.shape[0])

    def _gain_offset(self) -> tuple[np.ndarray, np.ndarray]:
        span = self.xmax - self.xmin
        const = span == 0
        gain = np.where(const, 1.0, (self.ymax - self.ymin) / np.where(const, 1.0, span))
        # y = yoff + gain * (x - xmin); a constant column goes to the middle of the range
        yoff = np.where(const, 0.5 * (self.ymin + self.ymax), self.ymin)
        return gain, yoff

    def apply(self, x) -> np.ndarray:
        """Map ``x`` (``(N, n)``, or ``(N,)`` when ``n == 1``) to the range."""
        x = np.asarray(x, dtype=np.float64)
        gain, yoff = self._gain_offset()
        if x.ndim == 1 and self.n == 1:
            return yoff[0] + gain[0] * (x - self.xmin[0])
        return yoff + gain * (x - self.xmin)

    def inverse(self, y) -> np.ndarray:
        """The inverse of :meth:`apply`."""
        y = np.asarray(y, dtype=np.float64)
        gain, yoff = self._gain_offset()
        if y.ndim == 1 and self.n == 1:
            return self.xmin[0] + (y - yoff[0]) / gain[0]
        return self.xmin + (y - yoff) / gain


def _check_transform(name: str) -> None:
    if name not in TARGET_TRANSFORMS:
        raise ValueError(f"target transform {name!r} is not one of {', '.join(TARGET_TRANSFORMS)}")


def transform_target(name: str, y) -> np.ndarray:
    """Apply target transform ``name`` to ``y`` (``"log"`` needs every value > 0)."""
    _check_transform(name)
    y = np.asarray(y, dtype=np.float64)
    if name == "none":
        return y.copy()
    bad = int(np.count_nonzero(~(y > 0)))
    if bad:
        raise ValueError(
            f"target transform 'log' needs targets > 0; {bad} of {y.size} are <= 0 or NaN"
        )
    return np.log(y)


def inverse_transform_target(name: str, z) -> np.ndarray:
    """The inverse of :func:`transform_target`."""
    _check_transform(name)
    z = np.asarray(z, dtype=np.float64)
    return z.copy() if name == "none" else np.exp(z)
