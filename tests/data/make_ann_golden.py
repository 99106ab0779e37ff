"""Regenerate the golden files of tests/test_ann.py (only when the model format changes).

    .venv/bin/python tests/data/make_ann_golden.py

Writes ann_golden_model.npz (a small 7-5-4-1 network trained for a few epochs on synthetic
data, log target) and ann_golden.npz (inputs X and the outputs y that model gives).
"""

from pathlib import Path

import numpy as np

from dragnet.ann import DragNetRegressor

HERE = Path(__file__).resolve().parent
NAMES = ("cgm_v", "cgm_s", "d_over_D", "porosity", "dx", "dy", "dz")


def synthetic(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, size=(n, 7))
    y = 1e-3 * np.exp(1.5 * X[:, 2] + 0.3 * np.sin(2 * X[:, 4]) + 0.1 * X[:, 5] ** 2)
    return X, y


def main():
    X, y = synthetic(120, 3)
    est = DragNetRegressor(
        hidden_layer_sizes=(5, 4),
        target_transform="log",
        max_epochs=8,
        random_state=11,
        feature_names=NAMES,
    ).fit(X, y)
    ids = [f"synthetic-{i:04d}" for i in range(len(y))]
    model = est.to_model(metadata={"purpose": "golden file of tests/test_ann.py"}, case_ids=ids)
    model.save(HERE / "ann_golden_model.npz")
    Xg = np.vstack([X[:5], synthetic(20, 4)[0], model.input_min, model.input_max])
    np.savez(HERE / "ann_golden.npz", X=Xg, y=model.predict(Xg))
    print(f"wrote golden files ({est.n_epochs_} epochs, {len(Xg)} golden rows)")


if __name__ == "__main__":
    main()
