"""dragnet.ann: Levenberg-Marquardt, Jacobian, early stopping, model files, shipped model."""

import csv
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dragnet.ann import (
    BAND_EDGES,
    DragModel,
    DragNetRegressor,
    LMOptions,
    MinMaxMap,
    ModelFileError,
    default_model_path,
    evaluate_model,
    levenberg_marquardt,
    lm_step,
    load_model,
    nguyen_widrow,
    plot_band_errors,
    plot_parity,
    plot_training_curve,
    random_split,
    read_training_csv,
    regression_metrics,
    relative_error_bands,
    transform_target,
)

torch = pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
TABLE51 = ROOT / "data" / "table51.csv"
NAMES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "dx", "dy", "dz")
FEATURES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "abs_dx", "abs_dy", "abs_dz")


def synthetic(n, seed, nf=7):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, nf))
    y = 1e-3 * np.exp(1.5 * X[:, 2] + 0.3 * np.sin(2 * X[:, 4]) + 0.1 * X[:, 5] ** 2)
    return X, y


# ---------------------------------------------------------------- import cost


def test_import_does_not_import_torch():
    code = (
        "import sys, numpy as np, dragnet, dragnet.ann\n"
        "from dragnet.ann import load_model, DragModel\n"
        "m = load_model()\n"
        "m.predict(np.vstack([m.input_min, m.input_max]))\n"
        "DragModel.load(sys.argv[1])\n"
        "bad = [k for k in ('torch', 'sklearn', 'matplotlib') if k in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code, str(DATA / "ann_golden_model.npz")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr


# ---------------------------------------------------------------- maps and init


def test_minmax_map_roundtrip_and_constant_column():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 3)) * [1e-6, 1.0, 0.0] + [0.0, 5.0, 0.32]
    m = MinMaxMap.fit(X)
    Y = m.apply(X)
    assert np.allclose(Y[:, :2].min(axis=0), -1) and np.allclose(Y[:, :2].max(axis=0), 1)
    assert np.all(Y[:, 2] == 0.0)  # constant column -> middle of the range
    np.testing.assert_allclose(m.inverse(Y), X, rtol=1e-12, atol=1e-18)
    t = MinMaxMap.fit(X[:, 1], 0.1, 0.9)
    assert t.apply(X[:, 1]).min() == pytest.approx(0.1) and t.apply(X[:, 1]).max() == 0.9
    with pytest.raises(ValueError, match="log"):
        transform_target("log", [1.0, 0.0])


def test_nguyen_widrow_magnitudes_and_seed():
    sizes, acts = (7, 20, 20, 1), ("tanh", "tanh", "logistic")
    a = nguyen_widrow(sizes, acts, np.random.default_rng(5))
    b = nguyen_widrow(sizes, acts, np.random.default_rng(5))
    for (wa, ba), (wb, bb) in zip(a, b, strict=True):
        assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    # rows of W: 0.7 s^(1/r) scaled to the active range (tanh [-2, 2], logistic [-4, 4])
    np.testing.assert_allclose(np.linalg.norm(a[0][0], axis=1), 2 * 0.7 * 20 ** (1 / 7))
    np.testing.assert_allclose(np.linalg.norm(a[1][0], axis=1), 2 * 0.7 * 20 ** (1 / 20))
    np.testing.assert_allclose(np.linalg.norm(a[2][0], axis=1), 4 * 0.7)
    assert a[2][1][0] == 0.0
    np.testing.assert_allclose(
        np.abs(a[0][1]), 2 * 0.7 * 20 ** (1 / 7) * np.abs(np.linspace(-1, 1, 20))
    )


def test_random_split_like_dividerand():
    tr, va, te = random_split(2712, (0.7, 0.15, 0.15), np.random.default_rng(0))
    assert (len(va), len(te), len(tr)) == (407, 407, 2712 - 814)
    assert np.array_equal(np.sort(np.concatenate([tr, va, te])), np.arange(2712))


# ---------------------------------------------------------------- Jacobian


def test_jacobian_matches_finite_differences_and_autograd():
    from dragnet.ann._jacobian import TorchNet, autograd_jacobian
    from dragnet.ann._network import forward, pack

    sizes, acts = (4, 6, 5, 1), ("tanh", "tanh", "logistic")
    layers = nguyen_widrow(sizes, acts, np.random.default_rng(1))
    theta = pack(layers)
    x = np.random.default_rng(2).uniform(-1, 1, size=(9, 4))
    net = TorchNet(sizes, acts)
    th, xt = torch.from_numpy(theta), torch.from_numpy(x)
    y, jac = net.forward_jacobian(th, xt)
    np.testing.assert_allclose(y.numpy(), forward(layers, acts, x)[:, 0], rtol=1e-14)
    h = 1e-6
    fd = np.empty_like(jac.numpy())
    for k in range(theta.size):
        tp, tm = th.clone(), th.clone()
        tp[k] += h
        tm[k] -= h
        fd[:, k] = (net.forward(tp, xt) - net.forward(tm, xt)).numpy() / (2 * h)
    np.testing.assert_allclose(jac.numpy(), fd, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(jac.numpy(), autograd_jacobian(net, th, xt).numpy(), atol=1e-13)


# ---------------------------------------------------------------- Levenberg-Marquardt


def test_lm_step_solves_the_damped_normal_equations():
    rng = np.random.default_rng(3)
    J, e, mu = rng.normal(size=(40, 6)), rng.normal(size=40), 0.37
    dx = lm_step(torch.from_numpy(J), torch.from_numpy(e), mu).numpy()
    q = len(e)
    np.testing.assert_allclose((J.T @ J / q + mu * np.eye(6)) @ dx, -J.T @ e / q, atol=1e-13)
    np.testing.assert_allclose(dx, np.linalg.solve(J.T @ J + mu * q * np.eye(6), -J.T @ e))


def _exp_problem():
    rng = np.random.default_rng(4)
    t = np.linspace(0, 3, 30)
    y = 2.0 * np.exp(-1.3 * t) + 0.5 + 0.01 * rng.normal(size=t.size)
    tt, yt = torch.from_numpy(t), torch.from_numpy(y)

    def res(x):
        return x[0] * torch.exp(x[1] * tt) + x[2] - yt

    def res_jac(x):
        ex = torch.exp(x[1] * tt)
        return res(x), torch.stack([ex, x[0] * tt * ex, torch.ones_like(tt)], dim=1)

    def res_np(x):
        return x[0] * np.exp(x[1] * t) + x[2] - y

    return res, res_jac, res_np


def test_lm_converges_to_the_scipy_least_squares_optimum():
    from scipy.optimize import least_squares

    res, res_jac, res_np = _exp_problem()
    x0 = np.array([1.0, -0.5, 0.0])
    out = levenberg_marquardt(res_jac, res, x0, options=LMOptions(min_grad=1e-15, max_epochs=500))
    ref = least_squares(res_np, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert out.stop_reason in ("mu_max", "min_grad")
    np.testing.assert_allclose(out.x, ref.x, rtol=1e-8)
    # the error decreased monotonically (a step is accepted only if it lowers the error)
    assert np.all(np.diff(out.history["train"]) <= 0)


def test_lm_rejected_step_raises_mu():
    res, res_jac, _ = _exp_problem()
    out = levenberg_marquardt(
        res_jac, res, np.array([1.0, -0.5, 0.0]), options=LMOptions(min_grad=0.0)
    )
    mu = out.history["mu"]
    # accepted: mu * 0.1, rejected: mu * 10 per retry; ends above mu_max
    ratios = mu[1:] / mu[:-1]
    # between recorded epochs: one acceptance (x 0.1) after k >= 0 rejections (x 10 each)
    k = np.log10(ratios) + 1.0
    assert np.allclose(k, np.round(k), atol=1e-9) and np.all(np.round(k) >= 0)
    assert np.any(np.round(k) >= 1)  # some steps were rejected before one was accepted
    assert out.stop_reason == "mu_max" and mu[-1] > 1e10


def _scripted_linear_problem(outcomes):
    """Linear least squares whose trial steps are rejected as ``outcomes`` says (False)."""
    rng = np.random.default_rng(8)
    A, b = torch.from_numpy(rng.normal(size=(30, 3))), torch.from_numpy(rng.normal(size=30))
    trials = []

    def res(x):  # trial steps only
        ok = outcomes[len(trials)]
        trials.append(x.clone())
        return (A @ x - b) * (1.0 if ok else 1e3)  # 1e3: the error rises, the step is rejected

    def res_jac(x):
        return A @ x - b, A

    return res, res_jac, trials, (A, b)


def test_lm_mu_follows_trainlm_exactly_through_rejections():
    # a linear problem: every damped step lowers the error, so only the script rejects
    outcomes = [True, False, False, True, False, True, True]
    res, res_jac, trials, (A, b) = _scripted_linear_problem(outcomes)
    out = levenberg_marquardt(
        res_jac, res, np.zeros(3), options=LMOptions(mu=10.0, max_epochs=4, min_grad=0.0)
    )
    assert out.stop_reason == "max_epochs" and len(trials) == len(outcomes)
    # x 0.1 on acceptance, x 10 per rejection: 10 -> 1 -> (10, 100) 10 -> (100) 10 -> 1
    np.testing.assert_allclose(out.history["mu"], [10.0, 1.0, 10.0, 10.0, 1.0], rtol=1e-12)
    assert np.all(np.diff(out.history["train"]) < 0)
    # epoch 2 tries mu = 1, 10, 100, each from x1 (a rejected step is not taken): the trials
    # are x1 + dx with (J'J/Q + mu I) dx = -J'e/Q
    x1 = trials[0]
    jj, je = A.T @ A / 30, A.T @ (A @ x1 - b) / 30
    for k, mu in zip((1, 2, 3), (1.0, 10.0, 100.0), strict=True):
        dx = torch.linalg.solve(jj + mu * torch.eye(3, dtype=A.dtype), -je)
        np.testing.assert_allclose(trials[k].numpy(), (x1 + dx).numpy(), rtol=1e-12, atol=1e-15)


def test_lm_stops_at_mu_max_without_moving():
    res, res_jac, trials, _ = _scripted_linear_problem([True] + [False] * 10)
    out = levenberg_marquardt(
        res_jac, res, np.zeros(3), options=LMOptions(mu=10.0, mu_max=1e3, min_grad=0.0)
    )
    # epoch 2: trials at mu 1, 10, 100, 1000 rejected, then mu 1e4 > mu_max: no step, stop
    assert out.stop_reason == "mu_max" and out.epochs == 2 and len(trials) == 5
    assert out.history["train"][2] == out.history["train"][1]
    np.testing.assert_array_equal(out.x_last, trials[0].numpy())
    assert out.history["mu"][-1] == pytest.approx(1e4)


def test_early_stopping_after_exactly_max_fail_rising_epochs():
    rng = np.random.default_rng(5)
    A, b = rng.normal(size=(60, 8)), rng.normal(size=60)
    At, bt = torch.from_numpy(A), torch.from_numpy(b)

    def res(x):
        return At @ x - bt

    def res_jac(x):
        return res(x), At

    seq = [10.0, 9.0, 8.0, 7.0, 6.5, 6.6, 6.7, 6.8, 6.9, 7.0, 7.1, 7.2, 7.3]
    seen = []

    def val(x):
        seen.append(x.numpy().copy())
        return seq[len(seen) - 1]

    # a large initial mu makes every early step small but accepted (linear problem)
    out = levenberg_marquardt(
        res_jac, res, np.zeros(8), val_error=val, options=LMOptions(mu=1e8, min_grad=0.0)
    )
    assert out.stop_reason == "validation"
    assert out.best_epoch == 4 and out.epochs == 4 + 6
    np.testing.assert_array_equal(out.history["val"], seq[: out.epochs + 1])
    np.testing.assert_array_equal(out.x, seen[4])  # the best weights, not the last
    assert not np.array_equal(out.x_last, seen[4])


def test_estimator_early_stopping_keeps_best_weights():
    X, y = synthetic(200, 6)
    y = y * (1 + 0.2 * np.random.default_rng(7).normal(size=y.size))  # noisy: overfits
    est = DragNetRegressor(hidden_layer_sizes=(8, 8), random_state=1, max_epochs=200).fit(X, y)
    assert est.stop_reason_ == "validation"
    h = est.history_
    assert est.n_epochs_ == est.best_epoch_ + 6 and len(h.epoch) == est.n_epochs_ + 1
    assert h.val[est.best_epoch_] == np.nanmin(h.val)
    assert np.all(h.val[est.best_epoch_ + 1 :] >= h.val[est.best_epoch_])
    # the fitted weights give the best-epoch validation MSE (in drag units for "none")
    p = est.predict(X[est.val_idx_])
    np.testing.assert_allclose(
        np.mean((p - y[est.val_idx_]) ** 2), h.val[est.best_epoch_], rtol=1e-9
    )


# ---------------------------------------------------------------- estimator


def test_estimator_sklearn_api_and_seed_reproducibility():
    from sklearn.base import clone
    from sklearn.exceptions import NotFittedError

    X, y = synthetic(300, 8)
    est = DragNetRegressor((8, 8), max_epochs=40, random_state=3, target_transform="log")
    with pytest.raises(NotFittedError):
        est.predict(X)
    assert est.get_params()["max_epochs"] == 40
    assert est.fit(X, y) is est
    again = clone(est).fit(X, y)
    for (w1, b1), (w2, b2) in zip(est.weights_, again.weights_, strict=True):
        assert np.array_equal(w1, w2) and np.array_equal(b1, b2)
    assert np.array_equal(est.test_idx_, again.test_idx_)
    other = clone(est).set_params(random_state=4).fit(X, y)
    assert not np.array_equal(other.weights_[0][0], est.weights_[0][0])
    assert est.score(X, y) == pytest.approx(
        1 - np.sum((y - est.predict(X)) ** 2) / np.sum((y - y.mean()) ** 2)
    )
    assert est.score(X[est.test_idx_], y[est.test_idx_]) > 0.9
    assert est.feature_names_ == tuple(f"x{i}" for i in range(7))
    assert np.array_equal(est.input_min_, X.min(axis=0))


def test_estimator_learns_and_accepts_an_eighth_feature(tmp_path):
    X, y = synthetic(400, 9, nf=8)
    names = NAMES + ("faxen",)
    est = DragNetRegressor((8, 8), max_epochs=100, target_transform="log", feature_names=names)
    est.fit(X, y)
    assert est.layer_sizes_ == (8, 8, 8, 1)
    m = est.to_model(case_ids=[f"c{i}" for i in range(len(y))])
    assert m.feature_names == names and m.input_min.shape == (8,)
    m2 = DragModel.load(m.save(tmp_path / "m8.npz"))
    assert np.array_equal(m2.predict(X), est.predict(X))
    rel = np.abs(est.predict(X) - y) / y
    assert np.median(rel[est.test_idx_]) < 0.02


@pytest.mark.parametrize(
    "params, message",
    [
        (dict(hidden_layer_sizes=4), "hidden_layer_sizes must be a non-empty sequence"),
        (dict(hidden_layer_sizes=(8, 0)), "positive integers"),
        (dict(hidden_activation="relu"), "hidden_activation 'relu' is not one of"),
        (dict(max_epochs=2.7), "max_epochs must be an integer >= 0, got 2.7"),
        (dict(max_fail=0), "max_fail must be an integer >= 1"),
        (dict(random_state=-1), "random_state must be None or an integer >= 0, got -1"),
        (dict(target_range=(-1.0, 1.0)), r"target range \(-1, 1\) must lie strictly inside"),
        (dict(target_range=(0.0, 1.0)), "strictly inside the \\(0, 1\\)"),
        (dict(length_scale=0.0), "length_scale must be a cell side > 0"),
    ],
)
def test_estimator_rejects_bad_parameters_before_training(params, message):
    X, y = synthetic(50, 2)
    with pytest.raises(ValueError, match=message):
        DragNetRegressor(**params).fit(X, y)
    # a linear output reaches any target range
    DragNetRegressor((3,), output_activation="linear", target_range=(-1, 1), max_epochs=1).fit(X, y)


def test_estimator_takes_dataframe_columns_by_name_not_position():
    pd = pytest.importorskip("pandas")
    X, y = synthetic(120, 3)
    df = pd.DataFrame(X, columns=NAMES)
    est = DragNetRegressor((4,), max_epochs=5, random_state=0).fit(df, y)
    assert list(est.feature_names_in_) == list(NAMES)
    shuffled = df[list(reversed(NAMES))]
    np.testing.assert_array_equal(est.predict(shuffled), est.predict(X))
    with pytest.raises(ValueError, match="lacks the feature column.*cgm_v"):
        est.predict(df.rename(columns={"cgm_v": "q"}))
    # explicit feature_names take a frame's columns by name when fitting too
    named = DragNetRegressor((4,), max_epochs=5, random_state=0, feature_names=NAMES)
    np.testing.assert_array_equal(named.fit(shuffled, y).predict(X), est.predict(X))
    with pytest.raises(ValueError, match="lacks the feature column.*cgm_v.*named in"):
        named.fit(df.rename(columns={"cgm_v": "q"}), y)
    # the exported model reads a frame by name too, and agrees with the estimator
    model = est.to_model()
    np.testing.assert_array_equal(model.predict(shuffled), est.predict(X))
    np.testing.assert_array_equal(model.in_range(shuffled), model.in_range(X))
    with pytest.raises(ValueError, match="lacks the feature column.*cgm_v"):
        model.predict(df.rename(columns={"cgm_v": "q"}))
    # refitted on an array: the names of the earlier fit do not linger
    est.fit(X, y)
    assert not hasattr(est, "feature_names_in_")
    assert est.feature_names_ == tuple(f"x{i}" for i in range(7))
    with pytest.raises(ValueError, match="one entry per row of the fit.s split \\(120\\), got 3"):
        est.to_model(case_ids=["a", "b", "c"])


# ---------------------------------------------------------------- model files


def test_golden_model_predictions():
    m = DragModel.load(DATA / "ann_golden_model.npz")
    g = np.load(DATA / "ann_golden.npz")
    p = m.predict(g["X"])
    # bit for bit on the machine that wrote the file; across CPUs/numpy builds tanh/BLAS may
    # differ in the last bits, hence the 1e-13 relative tolerance
    np.testing.assert_allclose(p, g["y"], rtol=1e-13, atol=0)
    assert m.feature_names == NAMES and m.layer_sizes == (7, 5, 4, 1)
    assert m.length_scale == 0.01 and m.target_transform == "log"
    assert m.predict(g["X"][0]).shape == (1,)
    with pytest.raises(ValueError, match="shape"):
        m.predict(g["X"][:, :6])


def test_predict_in_chunks_agrees_with_row_by_row():
    # predict() works in passes of _PREDICT_CHUNK rows (a short tail joins the previous pass):
    # every row must come out as when predicted alone, to round-off
    from dragnet.ann._model import _PREDICT_CHUNK

    m = DragModel.load(DATA / "ann_golden_model.npz")
    X0 = np.load(DATA / "ann_golden.npz")["X"]
    rng = np.random.default_rng(4)
    for n in (_PREDICT_CHUNK + 7, 2 * _PREDICT_CHUNK + _PREDICT_CHUNK // 2):
        X = X0[rng.integers(0, len(X0), n)]
        p = m.predict(X)
        rows = rng.choice(n, 40, replace=False)
        rows[:3] = (0, n - 1, _PREDICT_CHUNK)
        single = np.array([m.predict(X[i])[0] for i in rows])
        np.testing.assert_allclose(p[rows], single, rtol=1e-13, atol=0)


def test_model_predict_edge_rows():
    m = load_model()
    assert m.predict(np.empty((0, 7))).shape == (0,)
    X = np.tile(np.array([0.01, 0.02, 0.1, 0.4, 0.1, 0.2, 0.1]), (4, 1))
    X[1, 0], X[2, 3], X[3, 6] = np.inf, np.nan, -np.inf
    p = m.predict(X)
    assert np.isfinite(p[0]) and np.all(np.isnan(p[1:]))  # not a saturated, finite drag


def test_save_load_roundtrip_is_bit_for_bit(tmp_path):
    m = DragModel.load(DATA / "ann_golden_model.npz")
    path = m.save(tmp_path / "sub" / "model.npz")
    m.save(path)  # overwrite: atomic replace, no temporary file left behind
    assert sorted(p.name for p in path.parent.iterdir()) == ["model.npz"]
    m2 = DragModel.load(path)
    X = np.load(DATA / "ann_golden.npz")["X"]
    assert np.array_equal(m.predict(X), m2.predict(X))
    a, b = m.to_arrays(), m2.to_arrays()
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert m2.metadata == m.metadata and m2.case_ids == m.case_ids
    # metadata as a trainer builds it (NaN, tuples) already holds what a reload gives back
    m3 = dataclasses.replace(m, metadata={"best_val_mse": float("nan"), "sizes": (20, 20)})
    assert m3.metadata == DragModel.load(m3.save(tmp_path / "m3.npz")).metadata


def _write_arrays(path, arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda a: a.update(format_version=np.array(2)), "format version 2 is not supported"),
        (lambda a: a.pop("W1"), "missing key 'W1'"),
        (lambda a: a.pop("format"), "not a dragnet.ann.DragModel file"),
        (lambda a: a.update(W0=a["W0"][:, :3]), "'W0' must be a float array of shape"),
        (lambda a: a.update(b2=np.array([np.nan])), "'b2' has non-finite values"),
        (lambda a: a.update(length_scale=np.array(-1.0)), "length_scale"),
        (lambda a: a.update(metadata=np.array("{not json")), "not valid JSON"),
        (lambda a: a.update(feature_names=np.array(["a", "b"])), "'feature_names' must be 7"),
        # a logistic output cannot reach a target mapped to [-1, 1]
        (lambda a: a.update(target_range=np.array([-1.0, 1.0])), "strictly inside the \\(0, 1\\)"),
        (lambda a: a.update(history_train=a["history_train"].astype(str)), "must be numeric"),
    ],
)
def test_bad_model_file_gives_a_clear_error(tmp_path, mutate, message):
    arrays = DragModel.load(DATA / "ann_golden_model.npz").to_arrays()
    mutate(arrays)
    path = _write_arrays(tmp_path / "bad.npz", arrays)
    with pytest.raises(ModelFileError, match=message) as err:
        DragModel.load(path)
    assert str(path) in str(err.value)
    assert isinstance(err.value, ValueError)


def test_corrupt_or_truncated_file_gives_a_clear_error(tmp_path):
    good = (DATA / "ann_golden_model.npz").read_bytes()
    cases = {
        "empty.npz": b"",
        "text.npz": b"hello, not a model\n",
        "truncated.npz": good[: len(good) // 2],
        "flipped.npz": good[:600] + bytes([good[600] ^ 0xFF]) + good[601:],
    }
    for name, content in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(ModelFileError) as err:
            DragModel.load(path)
        assert str(path) in str(err.value), name
    with pytest.raises(FileNotFoundError, match="no such model file"):
        load_model(tmp_path / "missing.npz")


# ---------------------------------------------------------------- evaluation


def test_metrics_and_bands():
    from sklearn.metrics import mean_squared_error, r2_score

    rng = np.random.default_rng(10)
    t = rng.uniform(1e-4, 1e-1, size=200)
    p = t * (1 + 0.01 * rng.normal(size=200))
    m = regression_metrics(t, p)
    assert m.mse == pytest.approx(mean_squared_error(t, p), rel=1e-12)
    assert m.r2 == pytest.approx(r2_score(t, p), rel=1e-12) and m.rmse == pytest.approx(
        np.sqrt(m.mse)
    )
    dod = np.r_[np.full(100, 0.01), np.full(100, 0.3)]
    bands = relative_error_bands(t, p, dod)
    assert [(b.lo, b.hi, b.n) for b in bands] == [(0.0, 0.025, 100), (0.2, 0.4, 100)]
    rel = np.abs(p - t) / t
    assert bands[1].median == pytest.approx(np.median(rel[100:]))
    assert bands[0].max == pytest.approx(rel[:100].max())
    assert BAND_EDGES[0] == 0 and BAND_EDGES[-1] == 1


# ---------------------------------------------------------------- CLI


def _dragnet(*args, timeout=300):
    exe = Path(sys.executable).with_name("dragnet")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "dragnet"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run(
        cmd + list(args), capture_output=True, text=True, timeout=timeout, env=env
    )


def _write_csv(path, n, seed):
    X, y = synthetic(n, seed)
    cols = ["case_id", "packing", *NAMES, "fem_drag", "L", "status"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(n):
            w.writerow([f"S-{seed}-{i:04d}", "SC", *X[i].tolist(), y[i], 0.01, "ok"])
        w.writerow([f"S-{seed}-failed", "SC", *[""] * 7, "", 0.01, "failed"])
    return path


def test_group_split_keeps_each_group_in_one_set_at_the_ratios():
    from dragnet.ann import group_split

    groups = [i // 4 for i in range(2000)] + list(range(1000, 1100))  # 500 fours, 100 ones
    tr, va, te = group_split(groups, (0.7, 0.15, 0.15), np.random.default_rng(3))
    assert sorted(np.concatenate([tr, va, te]).tolist()) == list(range(2100))
    where = {}
    for name, idx in (("tr", tr), ("va", va), ("te", te)):
        for i in idx:
            assert where.setdefault(groups[i], name) == name  # never in two sets
    assert 315 <= va.size <= 318 and 315 <= te.size <= 318  # round(0.15 n) + under a group
    again = group_split(groups, (0.7, 0.15, 0.15), np.random.default_rng(3))
    assert all(np.array_equal(a, b) for a, b in zip((tr, va, te), again, strict=True))
    with pytest.raises(ValueError, match="too few"):
        group_split([0, 0, 0, 1], (0.7, 0.15, 0.15), np.random.default_rng(0))  # no train


@pytest.mark.skipif(not TABLE51.is_file(), reason="no data/table51.csv")
def test_an_orbit_split_tests_no_image_of_a_training_cell():
    from dragnet.ann._training import orbits, train_from_csv

    kw = dict(max_epochs=1, seed=5)
    res = train_from_csv(TABLE51, split="orbit", **kw)
    labels = orbits(res.data)
    # the committed grid holds whole orbits: the symmetries pair most of its cells
    assert len(set(labels)) < 0.5 * len(labels)
    est = res.estimator

    def spread(e):
        sets = {}
        for name, idx in (("tr", e.train_idx_), ("va", e.val_idx_), ("te", e.test_idx_)):
            for i in idx:
                sets.setdefault(labels[i], set()).add(name)
        return sum(len(v) > 1 for v in sets.values())

    assert spread(est) == 0 and res.model.metadata["training"]["split"] == "orbit"
    n = len(labels)
    assert abs(est.test_idx_.size - 0.15 * n) < 10 and abs(est.val_idx_.size - 0.15 * n) < 10
    rnd = train_from_csv(TABLE51, **kw)  # the study's random split spreads many orbits
    assert spread(rnd.estimator) > 100 and rnd.model.metadata["training"]["split"] == "random"
    with pytest.raises(ValueError, match="split='sideways' is not one of"):
        train_from_csv(TABLE51, split="sideways", **kw)


def test_cli_train_and_evaluate(tmp_path):
    data = _write_csv(tmp_path / "d.csv", 120, 1)
    extra = _write_csv(tmp_path / "extra.csv", 30, 2)
    model = tmp_path / "m.npz"
    r = _dragnet("train", "--data", str(data), "--out", str(model), "--max-epochs", "5", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["data"]["n_rows_used"] == 120 and summary["data"]["n_rows_skipped"] == 1
    assert sum(summary["split"][k]["n"] for k in ("train", "val", "test")) == 120
    epochs = [ln for ln in r.stderr.splitlines() if ln.startswith("epoch ")]
    assert len(epochs) == summary["training"]["epochs"] + 1  # epochs 0..n
    assert "epoch MSEs in units of the transformed target, log(F/(dP L^2))" in r.stderr
    m = load_model(model)
    assert m.metadata["data"]["sha256"] and len(m.case_ids) == 120
    r = _dragnet(
        "evaluate", "--model", str(model), "--data", str(data), "--extra", str(extra),
        "--figures", str(tmp_path / "fig"), "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)
    assert ev["same_data_as_training"] is True and ev["same_cases_as_training"] is True
    assert {"train", "val", "test", "all", "extra"} <= set(ev["evaluation"]["sets"])
    for f in ev["figures"]:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any(f.endswith("training_curve.png") for f in ev["figures"])
    # the same rows in a file with an added column: the same cases, not the same file
    text = data.read_text().splitlines()
    wider = tmp_path / "wider.csv"
    wider.write_text("\n".join([text[0] + ",note"] + [t + "," for t in text[1:]]) + "\n")
    r = _dragnet("evaluate", "--model", str(model), "--data", str(wider), "--json")
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)
    assert (ev["same_data_as_training"], ev["same_cases_as_training"]) == (False, True)


def test_a_missing_offset_column_is_named_as_the_file_lacks_it(tmp_path):
    path = _write_csv(tmp_path / "d.csv", 10, 3)
    rows = [r.split(",") for r in path.read_text().splitlines()]
    k = rows[0].index("dx")
    path.write_text("\n".join(",".join(r[:k] + r[k + 1 :]) for r in rows) + "\n")
    with pytest.raises(ValueError, match=r"missing columns dx \(for abs_dx\)$"):
        read_training_csv(path, features=FEATURES)


def test_log_target_leaves_out_nonpositive_drags_and_says_so(tmp_path, caplog):
    from dragnet.ann import train_from_csv

    path = _write_csv(tmp_path / "d.csv", 80, 3)
    rows = path.read_text().splitlines()
    cells = rows[5].split(",")
    cells[1 + len(NAMES) + 1] = "-2e-06"  # fem_drag of case S-3-0004 (a Moffatt-eddy corner)
    rows[5] = ",".join(cells)
    path.write_text("\n".join(rows) + "\n")
    with caplog.at_level("WARNING", logger="dragnet.ann._training"):
        res = train_from_csv(path, max_epochs=2)
    meta = res.model.metadata["data"]
    assert meta["nonpositive_target_left_out"] == ["S-3-0004"]
    assert meta["n_rows_used"] == 79 and "S-3-0004" not in res.model.case_ids
    assert "1 rows with drag <= 0 left out" in caplog.text
    # evaluation reports that row apart: not as unseen, not in "all"
    from dragnet.ann import evaluate_model, read_training_csv

    ev = evaluate_model(res.model, read_training_csv(path, features=res.model.feature_names))
    assert ev.sets["left_out"].n == 1 and ev.sets["all"].n == 79 and "unseen" not in ev.sets
    with pytest.raises(ValueError, match="needs targets > 0"):  # the estimator itself refuses
        from dragnet.ann import DragNetRegressor

        DragNetRegressor(target_transform="log", max_epochs=1).fit(res.data.X, -res.data.y)


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--data", "missing.csv", "--out", "m.npz"], "--data='missing.csv': no such"),
        (["train", "--data", "{csv}", "--out", "m.npz", "--max-epochs", "0"], "[1, 100000]"),
        (["train", "--data", "{csv}", "--out", "m.npz", "--seed", "-1"], "--seed=-1 must be"),
        (["evaluate", "--model", "{csv}", "--data", "{csv}"], "not a model file"),
        (["train", "--data", "{csv}", "--out", "{dir}"], "is a directory; give the model"),
    ],
)  # fmt: skip
def test_cli_bad_input_one_line_exit_2(tmp_path, args, message):
    data = _write_csv(tmp_path / "d.csv", 20, 1)
    r = _dragnet(*[a.replace("{csv}", str(data)).replace("{dir}", str(tmp_path)) for a in args])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr


# ---------------------------------------------------------------- shipped model


def test_shipped_model_file_and_provenance():
    path = default_model_path()
    assert path.is_file() and path.parent.name == "models"
    m = load_model()
    assert m.feature_names == FEATURES and m.length_scale == 0.01
    assert m.layer_sizes == (7, 20, 20, 1) and m.activations == ("tanh", "tanh", "logistic")
    meta = m.metadata
    assert meta["data"]["n_rows_used"] == len(m.case_ids)
    from dragnet.ann._data import case_ids_sha256

    assert meta["data"]["case_ids_sha256"] == case_ids_sha256(m.case_ids)


@pytest.mark.skipif(not TABLE51.is_file(), reason="no data/table51.csv")
def test_shipped_model_meets_the_targets_on_its_test_split():
    """R² >= 0.999 on the test split and median relative error <= 2 % in every d/D band."""
    m = load_model()
    data = read_training_csv(TABLE51, features=m.feature_names)
    ev = evaluate_model(m, data)
    test = ev.sets["test"]
    assert test.n == int(np.sum(m.split == 2)), "test rows of the model missing from the CSV"
    r2 = test.metrics["network"].r2
    bands = test.bands["network"]
    report = f"test R2 {r2:.5f}, RMSE {test.metrics['network'].rmse:.3e}; " + ", ".join(
        f"d/D [{b.lo}, {b.hi}) n={b.n} median {100 * b.median:.2f} %" for b in bands
    )
    assert r2 >= 0.999, report
    assert all(b.median <= 0.02 for b in bands), report


HOLDOUT = ROOT / "data" / "random_holdout.csv"


@pytest.mark.skipif(not HOLDOUT.is_file(), reason="no data/random_holdout.csv")
def test_shipped_model_meets_the_holdout_target():
    """R² >= 0.99 on the random off-grid hold-out set, which training never saw."""
    m = load_model()
    ho = read_training_csv(HOLDOUT, features=m.feature_names)
    assert not set(ho.case_ids) & set(m.case_ids), "hold-out cases among the training rows"
    # nor did it choose the model among seeds (benchmarks/train_default.py --select-on)
    assert "holdout" not in m.metadata.get("selection", {}).get("criterion", "")
    s = evaluate_model(m, ho, extra={"hold-out": ho}).sets
    report = ", ".join(
        f"{k} R2 {s[k].metrics['network'].r2:.4f}"
        for k in ("hold-out", "hold-out:SC", "hold-out:BCC", "hold-out:FCC")
        if k in s
    )
    assert s["hold-out"].metrics["network"].r2 >= 0.99, report


@pytest.mark.skipif(not TABLE51.is_file(), reason="no data/table51.csv")
def test_figures_are_written(tmp_path):
    m = load_model()
    ev = evaluate_model(m, read_training_csv(TABLE51, features=m.feature_names))
    files = [
        plot_parity(ev.sets["all"], tmp_path / "p.png"),
        plot_band_errors(ev.sets["all"], tmp_path / "b.png"),
        plot_training_curve(m.history, m.metadata["training"]["best_epoch"], tmp_path / "c.png"),
    ]
    for f in files:
        assert f.stat().st_size > 1000


@pytest.mark.skipif(not TABLE51.is_file(), reason="no data/table51.csv")
def test_evaluation_reports_the_faxen_baseline():
    import csv

    m = load_model()
    data = read_training_csv(TABLE51, features=m.feature_names)
    s = evaluate_model(m, data).sets["all"]
    with open(TABLE51, newline="") as f:
        col = {r["case_id"]: float(r["faxen"]) for r in csv.DictReader(f) if r["status"] == "ok"}
    left = set(m.metadata["data"]["nonpositive_target_left_out"])
    used = [col[c] for c in data.case_ids if c not in left]
    np.testing.assert_array_equal(s.predictions["faxen"], used)
    # Faxén (no wall reflections) is a lower bound of the resolved drag nearly everywhere
    assert np.mean(s.predictions["faxen"] < s.y_true) > 0.9
    assert set(s.metrics) == {"network", "cgm_v", "cgm_s", "faxen"}


def test_evaluation_of_a_mixed_dataset_reports_each_packing(tmp_path):
    from dragnet.ann import evaluate_model, read_training_csv, regression_metrics

    m = DragModel.load(DATA / "ann_golden_model.npz")
    path = _write_csv(tmp_path / "mixed.csv", 40, 4)
    lines = path.read_text().splitlines()
    for i in range(1, 16):  # rows 0..14 become BCC
        lines[i] = lines[i].replace(",SC,", ",BCC,", 1)
    path.write_text("\n".join(lines) + "\n")
    data = read_training_csv(path, features=m.feature_names)
    ev = evaluate_model(m, read_training_csv(path, features=m.feature_names), extra={"x": data})
    assert {"x", "x:SC", "x:BCC"} <= set(ev.sets) and "x:FCC" not in ev.sets
    assert ev.sets["x:SC"].n + ev.sets["x:BCC"].n == ev.sets["x"].n == 40
    bcc = np.array([p == "BCC" for p in data.packing])
    assert bcc.sum() == 15
    ref = regression_metrics(data.y[bcc], m.predict(data.X[bcc]))
    assert ev.sets["x:BCC"].metrics["network"] == ref
    assert "x:BCC" in ev.table()


def test_evaluation_refuses_a_dataset_of_another_cell_side(tmp_path):
    m = DragModel.load(DATA / "ann_golden_model.npz")
    path = _write_csv(tmp_path / "big_cell.csv", 20, 6)
    path.write_text(path.read_text().replace(",0.01,", ",0.02,"))
    data = read_training_csv(path, features=m.feature_names)
    assert data.length_scale == 0.02
    # its offsets are lengths in a 2 cm cell: the model (1 cm) would read them at twice the scale
    with pytest.raises(ValueError, match="L = 0.02 m, but the model's offsets refer to L = 0.01"):
        evaluate_model(m, data)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda r: r[:5], r"line 3 has 5 fields, the header 12"),
        (lambda r: [*r, "9"], r"line 3 has 13 fields, the header 12"),
        (lambda r: [*r[:2], "abc", *r[3:]], r"line 3: cgm_v='abc' is not a finite number"),
        (lambda r: [*r[:9], "inf", *r[10:]], r"line 3: fem_drag='inf' is not a finite number"),
    ],
)
def test_a_malformed_ok_row_is_refused_with_its_line(tmp_path, edit, match):
    # a failed solve keeps its row (skipped); a row marked ok must be whole and numeric
    path = _write_csv(tmp_path / "d.csv", 5, 1)
    lines = path.read_text().splitlines()
    lines[2] = ",".join(edit(lines[2].split(",")))
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=match):
        read_training_csv(path)
