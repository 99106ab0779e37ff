"""The network in torch (float64): forward pass and the exact Jacobian of its output.

The Jacobian is analytic (backpropagation of each sample's output, vectorised over samples);
:func:`autograd_jacobian` computes the same matrix with batched autograd
(:func:`dragnet._compat.jacrev_vmap`) and is used by the tests as a cross-check. torch is
imported inside the functions only.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["TorchNet", "autograd_jacobian"]


def _act(name: str):
    import torch

    if name == "tanh":
        return torch.tanh
    if name == "logistic":
        return torch.sigmoid
    if name == "linear":
        return lambda z: z
    raise ValueError(f"unknown activation {name!r}")


def _dact(name: str, a):
    """Derivative of the activation in terms of its output ``a``."""
    if name == "tanh":
        return 1.0 - a * a
    if name == "logistic":
        return a * (1.0 - a)
    return a.new_ones(a.shape)


class TorchNet:
    """A feed-forward network whose parameters are one flat float64 vector.

    Parameters
    ----------
    sizes : sequence of int
        Layer sizes, inputs first, e.g. ``(7, 20, 20, 1)``; the output has one neuron.
    activations : sequence of str
        Activation of each non-input layer.

    Notes
    -----
    The flat vector is ``[W_1.ravel(), b_1, W_2.ravel(), b_2, ...]`` with ``W_k`` of shape
    ``(n_out, n_in)`` (:mod:`dragnet.ann._network`).
    """

    def __init__(self, sizes: Sequence[int], activations: Sequence[str]):
        if len(activations) != len(sizes) - 1:
            raise ValueError("one activation per non-input layer")
        if sizes[-1] != 1:
            raise ValueError("the output layer must have one neuron")
        self.sizes = tuple(int(s) for s in sizes)
        self.activations = tuple(activations)
        self._slices = []
        k = 0
        for i, o in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            self._slices.append((k, k + o * i, k + o * i + o, o, i))
            k += o * i + o
        self.n_parameters = k

    def _layers(self, theta):
        for (s, m, e, o, i), name in zip(self._slices, self.activations, strict=True):
            yield theta[s:m].reshape(o, i), theta[m:e], name

    def forward(self, theta, x):
        """Output ``(N,)`` for inputs ``x`` ``(N, n_in)`` (both float64 tensors)."""
        a = x
        for w, b, name in self._layers(theta):
            a = _act(name)(a @ w.T + b)
        return a[:, 0]

    def forward_jacobian(self, theta, x):
        """Output ``(N,)`` and its exact Jacobian ``(N, n_parameters)`` w.r.t. ``theta``."""
        import torch

        acts = [x]
        layers = list(self._layers(theta))
        for w, b, name in layers:
            acts.append(_act(name)(acts[-1] @ w.T + b))
        n = x.shape[0]
        jac = torch.empty((n, self.n_parameters), dtype=x.dtype, device=x.device)
        delta = _dact(layers[-1][2], acts[-1])  # (N, 1): d y / d z_L
        for k in range(len(layers) - 1, -1, -1):
            s, m, e, o, i = self._slices[k]
            a_prev = acts[k]
            jac[:, s:m] = (delta[:, :, None] * a_prev[:, None, :]).reshape(n, o * i)
            jac[:, m:e] = delta
            if k > 0:
                w = layers[k][0]
                delta = (delta @ w) * _dact(layers[k - 1][2], a_prev)
        return acts[-1][:, 0], jac


def autograd_jacobian(net: TorchNet, theta, x):
    """The Jacobian of :meth:`TorchNet.forward` by batched reverse-mode autograd."""
    from dragnet._compat import jacrev_vmap

    jacrev, vmap = jacrev_vmap()

    def one(xi, th):
        return net.forward(th, xi[None, :])[0]

    return vmap(jacrev(one, argnums=1), in_dims=(0, None))(x, theta)
