"""How much a random split flatters the test metrics: random against orbit splits, per seed.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/split_leakage.py [--data data/table51.csv]
        [--holdout data/random_holdout.csv] [--seeds 0 1 2 ...]

The Table 5.1 grid holds whole orbits of cells under the symmetries of the cell problem (the
x <-> z swap and the flow-reversed mirror image in y = L/2, ``dragnet.dataset.image_key``):
cells with the same drag, and with the default inputs (offset magnitudes) the y image has the
same inputs too. A random split (MATLAB dividerand, the study's) puts images of training cells
into the test split; an orbit split (``train_from_csv(split="orbit")``) keeps each orbit in one
set. For each seed and split, trained as the shipped model is (log target, 7 inputs): the
test split's R² and median relative error, and the same on the off-grid hold-out, which
neither split sees. A test split that scores much better than the hold-out under the random
split but not under the orbit split measures the leak.
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from dragnet.ann import read_training_csv  # noqa: E402
from dragnet.ann._training import train_from_csv  # noqa: E402


def _scores(model, data) -> tuple[float, float]:
    pred = model.predict(data.X)
    y = data.y
    r2 = 1.0 - np.sum((pred - y) ** 2) / np.sum((y - y.mean()) ** 2)
    return float(r2), float(np.median(np.abs(pred / y - 1)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "table51.csv")
    ap.add_argument("--holdout", type=Path, default=ROOT / "data" / "random_holdout.csv")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    args = ap.parse_args(argv)
    print(f"# data {args.data.name}, hold-out {args.holdout.name}; seeds {args.seeds}")
    print(
        f"{'split':7s} {'seed':>4s} {'epochs':>6s} {'test R2':>9s} {'test med':>9s}"
        f" {'hold R2':>9s} {'hold med':>9s}"
    )
    rows = {"random": [], "orbit": []}
    hold = None
    for seed in args.seeds:
        for split in rows:
            res = train_from_csv(args.data, seed=seed, split=split)
            if hold is None:
                hold = read_training_csv(args.holdout, features=res.model.feature_names)
            test = res.data.rows(np.isin(np.arange(res.data.y.size), res.estimator.test_idx_))
            t = _scores(res.model, test)
            h = _scores(res.model, hold)
            rows[split].append((*t, *h))
            ep = res.model.metadata["training"]["epochs"]
            print(
                f"{split:7s} {seed:4d} {ep:6d} {t[0]:9.5f} {100 * t[1]:8.3f}% {h[0]:9.5f}"
                f" {100 * h[1]:8.3f}%",
                flush=True,
            )
    for split, v in rows.items():
        a = np.array(v)
        med = np.median(a, axis=0)
        print(
            f"# {split}: medians over seeds: test R2 {med[0]:.5f}, test median rel. error "
            f"{100 * med[1]:.3f} %; hold-out R2 {med[2]:.5f}, median rel. error "
            f"{100 * med[3]:.3f} %"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
