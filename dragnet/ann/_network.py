"""The feed-forward network in numpy: activations, forward pass, Nguyen–Widrow initialisation.

Weights follow MATLAB's convention: layer ``k`` has ``W`` of shape ``(n_out, n_in)`` and ``b``
of shape ``(n_out,)``, and computes ``a_k = f_k(a_{k-1} @ W.T + b)``. The flat parameter vector
(the one Levenberg–Marquardt works on) is ``[W_1.ravel(), b_1, W_2.ravel(), b_2, ...]`` (row-major
``W``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "ACTIVATIONS",
    "ACTIVE_RANGE",
    "OUTPUT_RANGE",
    "Layer",
    "forward",
    "n_parameters",
    "pack",
    "unpack",
    "nguyen_widrow",
]

Layer = tuple[np.ndarray, np.ndarray]


def _logistic(z: np.ndarray) -> np.ndarray:
    # 1/(1+exp(-z)) without overflow for large |z|
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def _linear(z: np.ndarray) -> np.ndarray:
    return z


#: Activation name -> numpy function.
ACTIVATIONS = {"tanh": np.tanh, "logistic": _logistic, "linear": _linear}

#: Active input range of each activation (MATLAB's ``active`` of tansig/logsig/purelin),
#: used by the Nguyen–Widrow initialisation.
ACTIVE_RANGE = {"tanh": (-2.0, 2.0), "logistic": (-4.0, 4.0), "linear": (-1.0, 1.0)}

#: Open range of the values each activation can output: a target mapped to its ends or beyond
#: can never be reached (the output weights would grow without bound).
OUTPUT_RANGE = {"tanh": (-1.0, 1.0), "logistic": (0.0, 1.0), "linear": (-np.inf, np.inf)}


def output_range_problem(activation: str, lo: float, hi: float) -> str | None:
    """Why a target mapped to ``[lo, hi]`` does not fit the output ``activation`` (or None)."""
    a, b = OUTPUT_RANGE.get(activation, (-np.inf, np.inf))
    if a < lo < hi < b:
        return None
    return (
        f"target range ({lo:g}, {hi:g}) must lie strictly inside the ({a:g}, {b:g}) "
        f"that a {activation} output can reach"
    )


def forward(layers: Sequence[Layer], activations: Sequence[str], x: np.ndarray) -> np.ndarray:
    """Output of the network for the (already mapped) inputs ``x`` of shape ``(N, n_in)``.

    Returns an array of shape ``(N, n_out)``.
    """
    # one sample per column: W @ A multiplies a small matrix into a long contiguous one, which
    # BLAS does several times faster than the (N, n_in) @ (n_in, n_out) product with its short
    # rows (46656 samples of the 7-20-20-1 network: ~5 ms instead of ~20 ms), and the
    # activations work in place
    a = np.asarray(x, dtype=np.float64).T
    for (w, b), name in zip(layers, activations, strict=True):
        z = w @ a
        z += b[:, None]
        if name == "tanh":
            a = np.tanh(z, out=z)
        elif name == "logistic":  # 0.5 (1 + tanh(z / 2)), as _logistic
            z *= 0.5
            np.tanh(z, out=z)
            z += 1.0
            z *= 0.5
            a = z
        else:
            a = ACTIVATIONS[name](z)
    return a.T


def n_parameters(sizes: Sequence[int]) -> int:
    """Number of weights and biases of a network with layer sizes ``sizes`` (inputs first)."""
    return int(sum(o * i + o for i, o in zip(sizes[:-1], sizes[1:], strict=True)))


def pack(layers: Sequence[Layer]) -> np.ndarray:
    """Flat parameter vector of ``layers``."""
    return np.concatenate([np.concatenate([w.ravel(), b.ravel()]) for w, b in layers])


def unpack(theta: np.ndarray, sizes: Sequence[int]) -> list[Layer]:
    """Layers ``[(W, b), ...]`` from a flat parameter vector (copies)."""
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (n_parameters(sizes),):
        raise ValueError(f"expected {n_parameters(sizes)} parameters, got shape {theta.shape}")
    out, k = [], 0
    for i, o in zip(sizes[:-1], sizes[1:], strict=True):
        w = theta[k : k + o * i].reshape(o, i).copy()
        k += o * i
        b = theta[k : k + o].copy()
        k += o
        out.append((w, b))
    return out


def nguyen_widrow(
    sizes: Sequence[int], activations: Sequence[str], rng: np.random.Generator
) -> list[Layer]:
    """Nguyen–Widrow initial weights, as MATLAB's ``initnw`` (every layer).

    For a layer of ``s`` neurons and ``r`` inputs ranging in ``[-1, 1]`` (mapped inputs, or the
    tanh outputs of the previous layer): ``W = 0.7 s^(1/r) * normr(U(-1, 1))``, biases evenly
    spaced in ``[-0.7 s^(1/r), 0.7 s^(1/r)]`` with the sign of the first weight of the row
    (0 for a single neuron), then both scaled from ``[-1, 1]`` to the activation's active
    input range (``[-2, 2]`` for tanh, ``[-4, 4]`` for the logistic function).

    Parameters
    ----------
    sizes : sequence of int
        Layer sizes, inputs first, e.g. ``(7, 20, 20, 1)``.
    activations : sequence of str
        Activation of each non-input layer (keys of :data:`ACTIVATIONS`).
    rng : numpy.random.Generator
        Source of the random directions (seed it for reproducible weights).
    """
    if len(activations) != len(sizes) - 1:
        raise ValueError(f"{len(sizes) - 1} layers need as many activations, got {activations}")
    layers = []
    for r, s, name in zip(sizes[:-1], sizes[1:], activations, strict=True):
        if name not in ACTIVATIONS:
            raise ValueError(f"unknown activation {name!r} (one of {', '.join(ACTIVATIONS)})")
        magw = 0.7 * s ** (1.0 / r)
        w = rng.uniform(-1.0, 1.0, size=(s, r))
        norms = np.sqrt(np.sum(w * w, axis=1, keepdims=True))
        w = magw * w / np.where(norms == 0, 1.0, norms)
        if s == 1:
            b = np.zeros(1)
        else:
            b = magw * np.linspace(-1.0, 1.0, s) * np.sign(w[:, 0])
        lo, hi = ACTIVE_RANGE[name]
        half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
        layers.append((half * w, half * b + mid))
    return layers
