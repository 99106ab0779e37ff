"""The trained drag law for inference: :class:`DragModel` (numpy only) and its ``.npz`` file.

File format (version :data:`FORMAT_VERSION`), a numpy ``.npz`` archive read with
``allow_pickle=False``:

=====================  ==========================================================================
key                    content
=====================  ==========================================================================
``format``             the string ``"dragnet.ann.DragModel"``
``format_version``     int, :data:`FORMAT_VERSION`
``layer_sizes``        int array, inputs first, e.g. ``[7, 20, 20, 1]``
``activations``        str array, one per non-input layer, e.g. ``["tanh", "tanh", "logistic"]``
``W<k>``, ``b<k>``     weights ``(n_out, n_in)`` and biases ``(n_out,)`` of layer ``k`` = 0, 1, ...
``feature_names``      str array, the input columns in order
``input_map``          float array ``(2, n)``: rows xmin, xmax of the input map
``input_range``        float array ``(2,)``: the range the inputs are mapped to (ymin, ymax)
``target_map``         float array ``(2,)``: xmin, xmax of the transformed target
``target_range``       float array ``(2,)``: the range the target is mapped to
``target_transform``   str, ``"none"`` or ``"log"``
``input_min/max``      float arrays ``(n,)``: input ranges seen in training
``length_scale``       float [m]: the cell side that the offsets dx, dy, dz refer to
``metadata``           str, a JSON object (metrics, data hash, versions, ...)
``case_ids``           optional str array: the dataset rows used (train, val and test)
``split``              optional int8 array: 0 train, 1 validation, 2 test, per ``case_ids`` entry
``history_<name>``     optional float arrays: per-epoch training record (``epoch``, ``train``,
                       ``val``, ``test``, ``mu``, ``grad``)
=====================  ==========================================================================
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ._mapping import TARGET_TRANSFORMS, MinMaxMap, inverse_transform_target
from ._network import ACTIVATIONS, forward, output_range_problem

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SPLIT_NAMES",
    "DragModel",
    "ModelFileError",
    "default_model_path",
    "load_model",
]

log = logging.getLogger(__name__)

#: Identifier stored in every model file.
FORMAT = "dragnet.ann.DragModel"
#: Version of the file layout; :meth:`DragModel.load` reads this version only.
FORMAT_VERSION = 1
#: Rows per pass of :meth:`DragModel.predict`: the layers' temporaries stay in cache (1.6x
#: faster at 5e4 rows than one pass). A short last pass joins the previous one; results agree
#: with one pass to round-off (BLAS may sum a short block differently).
_PREDICT_CHUNK = 8192
#: Names of the split codes 0, 1, 2 of the ``split`` array.
SPLIT_NAMES = ("train", "val", "test")
#: Keys of the per-epoch history.
HISTORY_KEYS = ("epoch", "train", "val", "test", "mu", "grad")


class ModelFileError(ValueError):
    """A model file that cannot be read: wrong format or version, missing key, corrupt data."""


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist") and not isinstance(obj, str):
        return _jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def columns_by_name(X, wanted, whose: str):
    """The columns ``wanted`` of the DataFrame ``X``, in that order, by their names.

    A ValueError names the missing ones (``whose`` says where the names come from).
    """
    cols = X.columns
    names = [str(c) for c in cols]
    missing = [str(f) for f in wanted if str(f) not in names]
    if missing:
        raise ValueError(
            f"X lacks the feature column(s) {', '.join(missing)} {whose} "
            f"(columns given: {', '.join(names)})"
        )
    return X[[cols[names.index(str(f))] for f in wanted]]


def _frozen(a, dtype=np.float64) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class DragModel:
    """A trained feed-forward drag law; numpy only, vectorised.

    Attributes
    ----------
    feature_names : tuple of str
        Input columns, in order (e.g. ``cgm_v, cgm_s, d_over_D, porosity, dx, dy, dz``).
    layers : tuple of (W, b)
        Weights ``(n_out, n_in)`` and biases ``(n_out,)`` per layer.
    activations : tuple of str
        Activation per layer (``tanh``, ``logistic``, ``linear``).
    input_map : MinMaxMap
        Map of the raw inputs to the network's input range.
    target_map : MinMaxMap
        Map of the transformed target to the output range (one column).
    target_transform : str
        ``"none"`` or ``"log"``, applied to the target before ``target_map``.
    input_min, input_max : numpy.ndarray
        Range of every input seen in training, shape ``(n_features,)``.
    length_scale : float
        Cell side [m] that the offsets ``dx, dy, dz`` refer to (0.01 m for Table 5.1).
    metadata : dict
        Provenance and metrics (JSON-compatible).
    case_ids, split : tuple of str and numpy.ndarray, optional
        Dataset rows trained on and their split codes (0 train, 1 val, 2 test).
    history : dict of str to numpy.ndarray, optional
        Per-epoch training record (keys of ``HISTORY_KEYS``).
    """

    feature_names: tuple[str, ...]
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    activations: tuple[str, ...]
    input_map: MinMaxMap
    target_map: MinMaxMap
    target_transform: str
    input_min: np.ndarray
    input_max: np.ndarray
    length_scale: float
    metadata: dict = field(default_factory=dict)
    case_ids: tuple[str, ...] | None = None
    split: np.ndarray | None = None
    history: dict | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        names = tuple(str(n) for n in self.feature_names)
        set_(self, "feature_names", names)
        layers = tuple((_frozen(w), _frozen(b)) for w, b in self.layers)
        set_(self, "layers", layers)
        set_(self, "activations", tuple(str(a) for a in self.activations))
        set_(self, "input_min", _frozen(self.input_min))
        set_(self, "input_max", _frozen(self.input_max))
        set_(self, "length_scale", float(self.length_scale))
        # as the file will hold it (NaN -> None, tuples -> lists): a loaded copy compares equal
        set_(self, "metadata", _jsonable(dict(self.metadata)))
        if self.case_ids is not None:
            set_(self, "case_ids", tuple(str(c) for c in self.case_ids))
        if self.split is not None:
            set_(self, "split", _frozen(self.split, np.int8))
        if self.history is not None:
            set_(self, "history", {k: _frozen(v) for k, v in self.history.items()})
        problems = _consistency_problems(self)
        if problems:
            raise ValueError("inconsistent DragModel: " + "; ".join(problems))

    # ------------------------------------------------------------------ properties
    @property
    def n_features(self) -> int:
        """Number of inputs."""
        return len(self.feature_names)

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """Layer sizes, inputs first."""
        return (int(self.layers[0][0].shape[1]),) + tuple(int(w.shape[0]) for w, _ in self.layers)

    # ------------------------------------------------------------------ inference
    def _as_inputs(self, X) -> np.ndarray:
        if getattr(X, "columns", None) is not None:
            # a DataFrame: its columns by name (their order may differ from the model's)
            X = columns_by_name(X, self.feature_names, "of the model")
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 1 and X.shape[0] == self.n_features:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(
                f"X must have shape (N, {self.n_features}) with columns "
                f"{', '.join(self.feature_names)}; got shape {X.shape}"
            )
        return X

    def predict(self, X) -> np.ndarray:
        """Normalised drag ``F_y / (dP L^2)`` for the rows of ``X``, shape ``(N,)``.

        ``X`` has shape ``(N, n_features)``, columns in the order of :attr:`feature_names`
        (a DataFrame is read by column name; a single row of shape ``(n_features,)`` is
        accepted). Rows with a NaN or infinite input give NaN. Inputs outside the training
        range are extrapolated without warning: :meth:`in_range` is the guard
        (:func:`dragnet.dem_hook.predict_drag` applies it).
        """
        X = self._as_inputs(X)
        out = np.empty(len(X))
        if len(X) == 0:
            return out
        starts = list(range(0, len(X), _PREDICT_CHUNK))
        if len(starts) > 1 and len(X) - starts[-1] < _PREDICT_CHUNK // 4:
            starts.pop()  # no short tail: it joins the previous pass
        for s, e in zip(starts, [*starts[1:], len(X)], strict=True):
            xs = self.input_map.apply(X[s:e])
            out[s:e] = forward(self.layers, self.activations, xs)[:, 0]
        out = inverse_transform_target(self.target_transform, self.target_map.inverse(out))
        bad = ~np.isfinite(X).all(axis=1)
        if bad.any():
            out[bad] = np.nan  # tanh would saturate on ±inf and return a finite drag
        return out

    def in_range(self, X, rtol: float = 0.0) -> np.ndarray:
        """Boolean mask ``(N,)``: rows whose every input lies in the training range.

        ``rtol`` widens each range by that fraction of its span.
        """
        X = self._as_inputs(X)
        pad = rtol * (self.input_max - self.input_min)
        return np.all((X >= self.input_min - pad) & (X <= self.input_max + pad), axis=1)

    # ------------------------------------------------------------------ file
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays written by :meth:`save` (keys of the file format)."""
        im, tm = self.input_map, self.target_map
        arrays = {
            "format": np.array(FORMAT),
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "layer_sizes": np.array(self.layer_sizes, dtype=np.int64),
            "activations": np.array(self.activations),
            "feature_names": np.array(self.feature_names),
            "input_map": np.vstack([im.xmin, im.xmax]),
            "input_range": np.array([im.ymin, im.ymax]),
            "target_map": np.array([tm.xmin[0], tm.xmax[0]]),
            "target_range": np.array([tm.ymin, tm.ymax]),
            "target_transform": np.array(self.target_transform),
            "input_min": np.asarray(self.input_min),
            "input_max": np.asarray(self.input_max),
            "length_scale": np.array(self.length_scale),
            "metadata": np.array(json.dumps(_jsonable(self.metadata), allow_nan=False)),
        }
        for k, (w, b) in enumerate(self.layers):
            arrays[f"W{k}"] = np.asarray(w)
            arrays[f"b{k}"] = np.asarray(b)
        if self.case_ids is not None:
            arrays["case_ids"] = np.array(self.case_ids, dtype=str)
            arrays["split"] = np.asarray(self.split, dtype=np.int8)
        if self.history is not None:
            for k, v in self.history.items():
                arrays[f"history_{k}"] = np.asarray(v, dtype=np.float64)
        return arrays

    def save(self, path) -> Path:
        """Write the model to ``path`` (``.npz``) atomically; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez_compressed(fh, **self.to_arrays())
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            with _suppress_oserror():
                os.unlink(tmp)
            raise
        log.info("wrote %s", path)
        return path

    @classmethod
    def load(cls, path) -> DragModel:
        """Read a model file written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            No such file.
        ModelFileError
            (a :class:`ValueError`) the file is not a model file of this version, misses a key,
            has arrays of the wrong shape or non-finite values, or is corrupt or truncated.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such model file")
        with open(path, "rb") as fh:
            magic = fh.read(4)
        if magic != b"PK\x03\x04":
            raise ModelFileError(
                f"{path}: not a model file (not an .npz/zip archive; empty, truncated or "
                "another format)"
            )
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception as err:  # noqa: BLE001 - zip, zlib, format errors: all "corrupt"
            raise ModelFileError(
                f"{path}: not a readable model file (corrupt or truncated?): "
                f"{type(err).__name__}: {err}"
            ) from None
        try:
            return cls.from_arrays(arrays)
        except ModelFileError as err:
            raise ModelFileError(f"{path}: {err}") from None

    @classmethod
    def from_arrays(cls, a: Mapping[str, np.ndarray]) -> DragModel:
        """Build a model from the arrays of a model file (checks version, keys and shapes)."""

        def need(key):
            if key not in a:
                raise ModelFileError(f"missing key {key!r}")
            return a[key]

        def text(key) -> str:
            v = need(key)
            if v.shape != () or v.dtype.kind != "U":
                raise ModelFileError(f"{key!r} must be a string")
            return str(v)

        def floats(key, shape) -> np.ndarray:
            v = need(key)
            if v.dtype.kind not in "fi" or v.shape != shape:
                raise ModelFileError(
                    f"{key!r} must be a float array of shape {shape}, got {v.dtype} {v.shape}"
                )
            v = v.astype(np.float64)
            if not np.all(np.isfinite(v)):
                raise ModelFileError(f"{key!r} has non-finite values")
            return v

        if "format" not in a or a["format"].shape != () or str(a["format"]) != FORMAT:
            raise ModelFileError(f"not a {FORMAT} file (key 'format' missing or different)")
        ver = need("format_version")
        if ver.shape != () or ver.dtype.kind not in "iu":
            raise ModelFileError("'format_version' must be an integer")
        if int(ver) != FORMAT_VERSION:
            raise ModelFileError(
                f"format version {int(ver)} is not supported (this dragnet reads version "
                f"{FORMAT_VERSION})"
            )
        sizes = need("layer_sizes")
        if sizes.ndim != 1 or sizes.size < 2 or sizes.dtype.kind not in "iu" or np.any(sizes < 1):
            raise ModelFileError(f"'layer_sizes' must be >= 2 positive integers, got {sizes}")
        sizes = tuple(int(s) for s in sizes)
        n = sizes[0]
        acts = need("activations")
        if acts.dtype.kind != "U" or acts.shape != (len(sizes) - 1,):
            raise ModelFileError(f"'activations' must be {len(sizes) - 1} strings")
        acts = tuple(str(s) for s in acts)
        bad = [s for s in acts if s not in ACTIVATIONS]
        if bad:
            raise ModelFileError(f"unknown activations {bad} (known: {', '.join(ACTIVATIONS)})")
        if sizes[-1] != 1:
            raise ModelFileError(f"the output layer must have 1 neuron, got {sizes[-1]}")
        layers = []
        for k, (i, o) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            layers.append((floats(f"W{k}", (o, i)), floats(f"b{k}", (o,))))
        names = need("feature_names")
        if names.dtype.kind != "U" or names.shape != (n,):
            raise ModelFileError(f"'feature_names' must be {n} strings, got shape {names.shape}")
        imap = floats("input_map", (2, n))
        irange = floats("input_range", (2,))
        tmap = floats("target_map", (2,))
        trange = floats("target_range", (2,))
        transform = text("target_transform")
        if transform not in TARGET_TRANSFORMS:
            raise ModelFileError(f"unknown target transform {transform!r}")
        try:
            input_map = MinMaxMap(imap[0], imap[1], irange[0], irange[1])
            target_map = MinMaxMap(tmap[:1], tmap[1:2], trange[0], trange[1])
        except ValueError as err:
            raise ModelFileError(f"bad input or target map: {err}") from None
        length = floats("length_scale", ())
        if not length > 0:
            raise ModelFileError(f"'length_scale' must be > 0, got {float(length)}")
        try:
            meta = json.loads(text("metadata"))
        except json.JSONDecodeError as err:
            raise ModelFileError(f"'metadata' is not valid JSON: {err}") from None
        if not isinstance(meta, dict):
            raise ModelFileError("'metadata' must be a JSON object")
        case_ids = split = None
        if "case_ids" in a or "split" in a:
            case_ids, split = need("case_ids"), need("split")
            if case_ids.dtype.kind != "U" or case_ids.ndim != 1 or split.shape != case_ids.shape:
                raise ModelFileError("'case_ids' and 'split' must be 1-D arrays of equal length")
            if split.dtype.kind not in "iu" or np.any((split < 0) | (split > 2)):
                raise ModelFileError("'split' codes must be 0, 1 or 2")
        history = None
        hkeys = [k for k in a if k.startswith("history_")]
        if hkeys:
            bad = [k for k in hkeys if np.asarray(a[k]).dtype.kind not in "fi"]
            if bad:
                raise ModelFileError(f"'history_*' arrays must be numeric, not {', '.join(bad)}")
            history = {k[len("history_") :]: np.asarray(a[k], dtype=np.float64) for k in hkeys}
            lens = {v.shape for v in history.values()}
            if len(lens) != 1 or len(next(iter(lens))) != 1:
                raise ModelFileError("'history_*' arrays must be 1-D of equal length")
        try:
            return cls(
                feature_names=tuple(str(s) for s in names),
                layers=tuple(layers),
                activations=acts,
                input_map=input_map,
                target_map=target_map,
                target_transform=transform,
                input_min=floats("input_min", (n,)),
                input_max=floats("input_max", (n,)),
                length_scale=float(length),
                metadata=meta,
                case_ids=None if case_ids is None else tuple(str(c) for c in case_ids),
                split=split,
                history=history,
            )
        except ValueError as err:
            raise ModelFileError(str(err)) from None


class _suppress_oserror:
    def __enter__(self):
        return self

    def __exit__(self, typ, val, tb):
        return typ is not None and issubclass(typ, OSError)


def _consistency_problems(m: DragModel) -> list[str]:
    out = []
    n = m.n_features
    if not m.layers:
        return ["no layers"]
    if len(m.activations) != len(m.layers):
        out.append(f"{len(m.layers)} layers but {len(m.activations)} activations")
    prev = n
    for k, (w, b) in enumerate(m.layers):
        if w.ndim != 2 or w.shape[1] != prev or b.shape != (w.shape[0],):
            out.append(f"layer {k}: W {w.shape} and b {b.shape} do not follow {prev} inputs")
            break
        prev = w.shape[0]
    if prev != 1:
        out.append(f"the output layer must have 1 neuron, has {prev}")
    if m.input_map.n != n or m.target_map.n != 1:
        out.append(f"input map has {m.input_map.n} columns, target map {m.target_map.n}")
    if m.input_min.shape != (n,) or m.input_max.shape != (n,):
        out.append(f"input_min/input_max must have shape ({n},)")
    if m.target_transform not in TARGET_TRANSFORMS:
        out.append(f"unknown target transform {m.target_transform!r}")
    if m.activations:
        problem = output_range_problem(
            m.activations[-1], float(m.target_map.ymin), float(m.target_map.ymax)
        )
        if problem:
            out.append(problem)
    if not (math.isfinite(m.length_scale) and m.length_scale > 0):
        out.append(f"length_scale must be > 0, got {m.length_scale}")
    if (m.case_ids is None) != (m.split is None) or (
        m.case_ids is not None and len(m.case_ids) != m.split.shape[0]
    ):
        out.append("case_ids and split must both be given, of equal length")
    for w, b in m.layers:
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            out.append("non-finite weights")
            break
    return out


def default_model_path() -> Path:
    """Path of the default model shipped inside the package (``dragnet/ann/models``)."""
    return Path(str(resources.files("dragnet.ann").joinpath("models", "default.npz")))


def load_model(path=None) -> DragModel:
    """Load a model file; ``None`` loads the default model shipped with dragnet."""
    if path is None:
        path = default_model_path()
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: the default model is missing (retrain it with "
                "'.venv/bin/python benchmarks/train_default.py')"
            )
    return DragModel.load(path)
