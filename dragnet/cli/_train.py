"""``dragnet train``: train the drag network on a dataset CSV and write a model file."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ._common import add_command, print_json, stdout_to_stderr

__all__ = ["register", "run", "MAX_EPOCHS_LIMIT"]

log = logging.getLogger(__name__)

#: Largest --max-epochs accepted.
MAX_EPOCHS_LIMIT = 100_000


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` subcommand."""
    p = add_command(
        subparsers,
        "train",
        run,
        help="train the 7-20-20-1 drag network (Levenberg-Marquardt) on a dataset CSV",
        description=(
            "Train the study's network (tanh-tanh-logistic, Nguyen-Widrow initialisation, "
            "Levenberg-Marquardt as MATLAB trainlm with validation early stopping) on the "
            "status=ok rows of a dataset CSV, with a seeded 70/15/15 split (random, or by orbit "
            "of symmetric cells with --split orbit), and write "
            "a versioned .npz model file (weights, maps, input ranges, data hash, rows and "
            "split, metrics). One progress line per epoch on stderr."
        ),
    )
    p.add_argument("--data", type=Path, required=True, help="dataset CSV (dragnet generate)")
    p.add_argument("--out", type=Path, required=True, help="model file to write (.npz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split and initial weights")
    p.add_argument(
        "--max-epochs", type=int, default=1000, help="Levenberg-Marquardt epochs at most"
    )
    p.add_argument(
        "--target-transform",
        choices=("log", "none"),
        default="log",
        help="fit log(fem_drag) (relative errors) or fem_drag itself (the study's setting)",
    )
    p.add_argument(
        "--features",
        default=None,
        help="comma-separated input columns, or abs_dx/abs_dy/abs_dz for offset magnitudes "
        "(default: cgm_v,cgm_s,d_over_D,porosity,abs_dx,abs_dy,abs_dz; the study's: "
        "cgm_v,cgm_s,d_over_D,porosity,dx,dy,dz)",
    )
    p.add_argument(
        "--split",
        choices=("random", "orbit"),
        default="random",
        help="random: rows at random (the study's); orbit: the cells that a symmetry of the "
        "cell problem maps onto each other (x <-> z swap, flow-reversed mirror in y = L/2) "
        "stay in one of train/validation/test, so none is tested on a copy of a training row",
    )
    p.add_argument("--quiet", action="store_true", help="no per-epoch progress on stderr")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout only")
    return p


def _check(args) -> tuple[str, ...] | None:
    if not args.data.is_file():
        raise ValueError(f"--data={str(args.data)!r}: no such file")
    parent = args.out.expanduser().resolve().parent
    if not parent.is_dir():
        raise ValueError(f"--out={str(args.out)!r}: directory {str(parent)!r} does not exist")
    if args.out.is_dir():
        raise ValueError(f"--out={str(args.out)!r} is a directory; give the model file's path")
    if args.seed < 0 or args.seed >= 2**32:
        raise ValueError(f"--seed={args.seed} must be in [0, 2^32)")
    if not 1 <= args.max_epochs <= MAX_EPOCHS_LIMIT:
        raise ValueError(f"--max-epochs={args.max_epochs} must be in [1, {MAX_EPOCHS_LIMIT}]")
    if args.features is None:
        return None
    names = tuple(s.strip() for s in args.features.split(",") if s.strip())
    if not names or len(set(names)) != len(names):
        raise ValueError(f"--features={args.features!r} must be distinct comma-separated columns")
    return names


def _mse_units(transform: str) -> str:
    """What the training MSEs measure (:func:`dragnet.ann.transform_target`)."""
    if transform == "none":
        return "units of the drag share F/(dP L^2)"
    return f"units of the transformed target, {transform}(F/(dP L^2))"


def _progress(rec) -> None:
    val = f"{rec.val:.3e}" if rec.val == rec.val else "-"
    test = f"{rec.test:.3e}" if rec.test == rec.test else "-"
    print(
        f"epoch {rec.epoch:4d}  train {rec.train:.3e}  val {val}  test {test}  "
        f"mu {rec.mu:.0e}  grad {rec.grad:.2e}  best {rec.best_epoch:4d}  "
        f"fails {rec.fails}  {rec.seconds:6.1f} s",
        file=sys.stderr,
        flush=True,
    )


def summary(res, out: Path) -> dict:
    """The JSON summary of a training run."""
    meta = res.model.metadata
    return {
        "model": str(out),
        "data": meta["data"],
        "split": meta["split"],
        "training": meta["training"],
        "params": meta["params"],
        "metrics": meta["metrics"],
    }


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet train``."""
    from dragnet.ann._data import FEATURES
    from dragnet.ann._training import train_from_csv

    features = _check(args) or FEATURES
    units = _mse_units(args.target_transform)
    with stdout_to_stderr(args.json):
        if not args.quiet:
            print(f"dragnet train: epoch MSEs in {units}", file=sys.stderr, flush=True)
        res = train_from_csv(
            args.data,
            features=features,
            seed=args.seed,
            max_epochs=args.max_epochs,
            target_transform=args.target_transform,
            callback=None if args.quiet else _progress,
            split=args.split,
        )
        res.model.save(args.out)
    if args.json:
        print_json(summary(res, args.out))
        return 0
    tr = res.model.metadata["training"]
    print(
        f"trained {'-'.join(map(str, res.model.layer_sizes))} on {res.data.y.size} rows of "
        f"{args.data}: {tr['epochs']} epochs, best {tr['best_epoch']} ({tr['stop_reason']}), "
        f"best val MSE {tr['best_val_mse']:.3e} in {units}, {res.seconds:.1f} s; wrote {args.out}"
    )
    print("metrics of the drag share F/(dP L^2) (MSE and RMSE in its units):")
    print(res.evaluation.table())
    return 0
