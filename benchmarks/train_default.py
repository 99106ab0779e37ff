"""Retrain the default drag model shipped in dragnet/ann/models/default.npz.

    .venv/bin/python benchmarks/train_default.py [--data data/table51.csv] [--seeds 0 [1 2 ...]]
        [--target-transform log] [--out dragnet/ann/models/default.npz]

Trains one network per seed (the split and the initial weights follow the seed) and keeps one.
Seeds whose validation split meets the issue's test-split targets (R² >= 0.999, median
relative error <= 2 % in every d/D band) come first; among them (all seeds if none does),
with ``--select-on CSV`` the one with the lowest MSE of the normalised drag on that dataset
(off-grid random cases, e.g. ``data/random_select.csv``: neither the training data nor the
hold-out), otherwise the one with the lowest best-validation MSE. The test split and the
hold-out play no part in the choice. Writes the model atomically and prints its metrics and
the training wall time. Reproducible: the same CSVs and seeds give the same model (same weights
on the same numpy/torch build).

Why an off-grid selection set: over 30 seeds on the Table 5.1 grid, the validation split's MSE
and R² do not rank the networks by their accuracy off the grid (rank correlation with the
hold-out R² about 0 or below), because a validation row always has grid neighbours in training.
"""

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from dragnet.ann import read_training_csv  # noqa: E402
from dragnet.ann._training import FEATURES, train_from_csv  # noqa: E402

#: The issue's test-split targets, applied to the validation split when choosing a seed.
VAL_R2 = 0.999
VAL_BAND_MEDIAN = 0.02


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default="data/table51.csv", help="relative to the repository root")
    p.add_argument("--out", default="dragnet/ann/models/default.npz")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--target-transform", choices=("log", "none"), default="log")
    p.add_argument("--max-epochs", type=int, default=1000)
    p.add_argument(
        "--extra-input",
        nargs="+",
        default=[],
        metavar="COLUMN",
        help="dataset columns added to the study's 7 inputs (e.g. faxen), for comparisons",
    )
    p.add_argument(
        "--select-on",
        default=None,
        metavar="CSV",
        help="choose the seed by the MSE on this dataset (relative to the repository root)",
    )
    args = p.parse_args(argv)
    os.chdir(ROOT)  # paths (and the data path recorded in the model) relative to the repo
    holdout = Path("data/random_holdout.csv")
    if args.select_on and holdout.exists() and Path(args.select_on).resolve() == holdout.resolve():
        p.error(f"--select-on {args.select_on}: the hold-out set must never choose the model")
    select = None

    t0 = time.perf_counter()
    best = best_key = best_score = best_ok = None
    for seed in args.seeds:
        res = train_from_csv(
            args.data,
            features=(*FEATURES, *args.extra_input),
            seed=seed,
            max_epochs=args.max_epochs,
            target_transform=args.target_transform,
        )
        tr = res.model.metadata["training"]
        test = res.evaluation.sets["test"].metrics["network"]
        score = tr["best_val_mse"]
        extra = ""
        if args.select_on:
            if select is None:  # the inputs the networks take (the same for every seed)
                select = read_training_csv(args.select_on, features=res.model.feature_names)
            score = float(np.mean((res.model.predict(select.X) - select.y) ** 2))
            extra = f", selection-set MSE {score:.3e}"
        print(
            f"seed {seed}: {tr['epochs']} epochs, best {tr['best_epoch']} ({tr['stop_reason']}), "
            f"best val MSE {tr['best_val_mse']:.3e}, test R2 {test.r2:.5f}{extra}, "
            f"{res.seconds:.1f} s",
            flush=True,
        )
        # the test-split targets, checked on the validation split (the test split
        # plays no part): a seed that meets them is preferred to any that does not
        val = res.evaluation.sets["val"]
        ok = val.metrics["network"].r2 >= VAL_R2 and all(
            b.median <= VAL_BAND_MEDIAN for b in val.bands["network"] if b.n
        )
        print(f"    validation split meets the test-split targets: {ok}", flush=True)
        key = (not ok, score)
        if best is None or key < best_key:
            best, best_key, best_score, best_ok = res, key, score, ok
    wall = time.perf_counter() - t0
    meta = dict(best.model.metadata)
    meta["selection"] = {
        "seeds": list(args.seeds),
        "chosen_seed": meta["params"]["random_state"],
        "criterion": (
            "among the seeds whose validation split meets the test-split targets (R2 >= "
            f"{VAL_R2}, every d/D band median <= {VAL_BAND_MEDIAN:.0%}; all seeds if none), "
            + (
                f"the lowest MSE of the normalised drag on {args.select_on}"
                if select is not None
                else "the lowest best-validation MSE"
            )
        ),
        "validation_meets_targets": bool(best_ok),
        "score": best_score,
        "total_time_s": wall,
        "command": "benchmarks/train_default.py " + " ".join(sys.argv[1:]),
    }
    if select is not None:
        meta["selection"].update(
            select_rows=len(select.case_ids), select_case_ids_sha256=select.case_ids_sha256
        )
    import dataclasses

    model = dataclasses.replace(best.model, metadata=meta)
    model.save(args.out)
    print(best.evaluation.table())
    print(
        f"chose seed {meta['selection']['chosen_seed']}; training wall time "
        f"{best.seconds:.1f} s for that seed, {wall:.1f} s for all {len(args.seeds)}; "
        f"wrote {args.out} ({meta['data']['n_rows_used']} rows, case_ids sha256 "
        f"{meta['data']['case_ids_sha256'][:12]}...)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
