"""The README's results table: the shipped model, CGM-V, CGM-S and Faxén beside the study.

    .venv/bin/python benchmarks/results_table.py [--data data/table51.csv]
        [--holdout data/random_holdout.csv] [--model FILE.npz]

Prints Markdown: data coverage, then MSE / RMSE / R² and the median relative error on the
model's test split and on the random hold-out set, with the study's values (SPEC §4), then
the network's median relative error per d/D band on both.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STUDY = {
    "network": ("3.8e-5", "0.999"),
    "cgm_s": ("0.0028", "0.8704"),
    "cgm_v": ("0.0032", "0.8307"),
}


def _faxen_metrics(csv, ids):
    import pandas as pd

    from dragnet.ann import regression_metrics

    df = pd.read_csv(csv)
    df = df[(df.status == "ok") & df.case_id.isin(ids)]
    m = regression_metrics(df.fem_drag.to_numpy(), df.faxen.to_numpy())
    rel = np.median(np.abs(df.faxen / df.fem_drag - 1))
    return m, rel


def main(argv=None) -> int:
    from dragnet.ann import evaluate_model, load_model, read_training_csv
    from dragnet.dataset import grid_cases

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "table51.csv")
    ap.add_argument("--holdout", type=Path, default=ROOT / "data" / "random_holdout.csv")
    ap.add_argument(
        "--model", type=Path, default=None, help="a model file (default: the shipped model)"
    )
    args = ap.parse_args(argv)
    model = load_model(args.model)  # None: the shipped model
    data = read_training_csv(args.data, features=model.feature_names)
    extra = {}
    if args.holdout.is_file():
        extra["hold-out"] = read_training_csv(args.holdout, features=model.feature_names)
    ev = evaluate_model(model, data, extra=extra)
    n_grid = len(grid_cases("all", clearance=2e-5))
    packs = {p: data.packing.count(p) for p in ("SC", "BCC", "FCC")}
    print(
        f"Data: `data/table51.csv` holds {data.y.size} of the {n_grid} valid Table 5.1 cases "
        f"(SC {packs['SC']}, BCC {packs['BCC']}, FCC {packs['FCC']}); the hold-out set "
        f"{extra['hold-out'].y.size if extra else 0} of 300. The shipped model is trained on "
        f"{model.metadata['data']['n_rows_used']} rows (70/15/15 split, seed "
        f"{model.metadata['params']['random_state']})."
    )
    print()
    print("| set | predictor | MSE | RMSE | R² | median rel. error | study RMSE / R² |")
    print("|---|---|---|---|---|---|---|")
    for name in [n for n in ("test", "hold-out") if n in ev.sets]:
        s = ev.sets[name]
        for p in ("network", "cgm_s", "cgm_v"):
            m = s.metrics[p]
            rel = np.median(np.abs(np.asarray(s.predictions[p]) / s.y_true - 1))
            st = " / ".join(STUDY[p]) if name == "test" else ""
            print(
                f"| {name} ({s.n}) | {p} | {m.mse:.3g} | {m.rmse:.3g} | {m.r2:.4f} | "
                f"{rel:.1%} | {st} |"
            )
        csv = args.data if name == "test" else args.holdout
        ids = (
            [model.case_ids[i] for i in np.flatnonzero(model.split == 2)]
            if name == "test"
            else list(extra["hold-out"].case_ids)
        )
        fm, frel = _faxen_metrics(csv, ids)
        row = f"| {name} ({s.n}) | faxen | {fm.mse:.3g} | {fm.rmse:.3g} | {fm.r2:.4f} |"
        print(f"{row} {frel:.1%} | |")
        for k in ("SC", "BCC", "FCC"):  # the network per packing (hold-out only)
            sk = ev.sets.get(f"{name}:{k}")
            if sk is None:
                continue
            m = sk.metrics["network"]
            rel = np.median(np.abs(np.asarray(sk.predictions["network"]) / sk.y_true - 1))
            print(
                f"| {name} {k} ({sk.n}) | network | {m.mse:.3g} | {m.rmse:.3g} | {m.r2:.4f} | "
                f"{rel:.1%} | |"
            )
    for name, what in (("test", "the test split"), ("hold-out", "the hold-out set (off the grid)")):
        if name not in ev.sets:
            continue
        print()
        print(f"Network: median relative error per d/D band on {what}:")
        print()
        print("| d/D band | n | network | CGM-S | CGM-V |")
        print("|---|---|---|---|---|")
        s = ev.sets[name]
        for i, b in enumerate(s.bands["network"]):
            if b.n:
                c, v = s.bands["cgm_s"][i], s.bands["cgm_v"][i]
                print(
                    f"| [{b.lo:g}, {b.hi:g}) | {b.n} | {b.median:.1%} | {c.median:.1%} | "
                    f"{v.median:.1%} |"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
