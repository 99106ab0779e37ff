"""Retrain the default drag model shipped in dragnet/ann/models/default.npz.

    .venv/bin/python benchmarks/train_default.py [--data data/table51.csv] [--seeds 0 [1 2 ...]]
        [--target-transform log] [--out dragnet/ann/models/default.npz]

Trains one network per seed (the split and the initial weights follow the seed), keeps the one
with the lowest best-validation MSE (the test split plays no part in the choice), writes it
atomically and prints its metrics and the training wall time. Reproducible: the same CSV and
seeds give the same model (same weights on the same numpy/torch build).
"""

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dragnet.ann._training import train_from_csv  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default="data/table51.csv", help="relative to the repository root")
    p.add_argument("--out", default="dragnet/ann/models/default.npz")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--target-transform", choices=("log", "none"), default="log")
    p.add_argument("--max-epochs", type=int, default=1000)
    args = p.parse_args(argv)
    os.chdir(ROOT)  # paths (and the data path recorded in the model) relative to the repo

    t0 = time.perf_counter()
    best = None
    for seed in args.seeds:
        res = train_from_csv(
            args.data, seed=seed, max_epochs=args.max_epochs, target_transform=args.target_transform
        )
        tr = res.model.metadata["training"]
        test = res.evaluation.sets["test"].metrics["network"]
        print(
            f"seed {seed}: {tr['epochs']} epochs, best {tr['best_epoch']} ({tr['stop_reason']}), "
            f"best val MSE {tr['best_val_mse']:.3e}, test R2 {test.r2:.5f}, "
            f"{res.seconds:.1f} s",
            flush=True,
        )
        if best is None or tr["best_val_mse"] < best.model.metadata["training"]["best_val_mse"]:
            best = res
    wall = time.perf_counter() - t0
    meta = dict(best.model.metadata)
    meta["selection"] = {
        "seeds": list(args.seeds),
        "chosen_seed": meta["params"]["random_state"],
        "criterion": "lowest best-validation MSE",
        "total_time_s": wall,
        "command": "benchmarks/train_default.py " + " ".join(sys.argv[1:]),
    }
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
