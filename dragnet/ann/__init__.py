"""The 7-20-20-1 Levenberg–Marquardt drag network (Section 5.4.2 of the study).

- :class:`DragModel` / :func:`load_model`: the trained drag law for inference (numpy only), read
  from a versioned ``.npz`` file; ``load_model()`` loads the default model shipped in
  ``dragnet/ann/models/default.npz``.
- :class:`MinMaxMap`: mapminmax-style input and target maps.

Importing this package is cheap: no torch (imported only by the training functions) and not
even numpy until a name is used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover - for linters and type checkers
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

__all__ = [
    "FORMAT_VERSION",
    "INPUT_RANGE",
    "TARGET_RANGE",
    "TARGET_TRANSFORMS",
    "DragModel",
    "MinMaxMap",
    "ModelFileError",
    "default_model_path",
    "forward",
    "inverse_transform_target",
    "load_model",
    "nguyen_widrow",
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
}


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
