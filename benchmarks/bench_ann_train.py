"""Train the 7-20-20-1 network on a synthetic dataset of the study's size and time it.

    .venv/bin/python benchmarks/bench_ann_train.py [--n 2712] [--max-epochs 1000]

On synthetic data (not the committed dataset), this checks that the Levenberg-Marquardt trainer
reaches the study's accuracy (R2 >= 0.999, RMSE ~4e-5, median relative error <= 2 %) and the
time budget (<= 5 min) on data of the same size, inputs and target range (1e-5 .. 0.1). The
synthetic target is a smooth function of the size ratio and the offsets.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dragnet.ann import DragNetRegressor, regression_metrics, relative_error  # noqa: E402


def synthetic(n, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, size=(n, 7))
    d = 0.02 + 0.7 * (X[:, 2] + 1) / 2
    y = 0.1 * d**2 * (1 + 0.3 * np.sin(2 * X[:, 4]) * np.cos(1.5 * X[:, 5]) + 0.2 * X[:, 6] ** 2)
    return X, y


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=2712)
    p.add_argument("--max-epochs", type=int, default=1000)
    args = p.parse_args()
    X, y = synthetic(args.n)
    print(f"{args.n} rows, target {float(y.min()):.2e} .. {float(y.max()):.2e}")
    for tf in ("none", "log"):
        est = DragNetRegressor(target_transform=tf, random_state=0, max_epochs=args.max_epochs)
        t = time.perf_counter()
        est.fit(X, y)
        dt = time.perf_counter() - t
        te = est.test_idx_
        m = regression_metrics(y[te], est.predict(X[te]))
        rel = relative_error(y[te], est.predict(X[te]))
        print(
            f"target {tf:4s}: {est.n_epochs_} epochs, best {est.best_epoch_} ({est.stop_reason_}), "
            f"{dt:.1f} s ({dt / max(est.n_epochs_, 1):.3f} s/epoch); test R2 {m.r2:.7f}, "
            f"RMSE {m.rmse:.2e}, relative error median {100 * float(np.median(rel)):.3f} %, "
            f"p90 {100 * float(np.quantile(rel, 0.9)):.3f} %"
        )


if __name__ == "__main__":
    main()
