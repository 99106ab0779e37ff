"""``dragnet evaluate``: accuracy of a model file beside CGM-V and CGM-S, with figures."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from ._common import add_command, print_json

__all__ = ["register", "run"]

log = logging.getLogger(__name__)


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``evaluate`` subcommand."""
    p = add_command(
        subparsers,
        "evaluate",
        run,
        help="MSE, RMSE, R2 and relative error by d/D band of a drag model vs CGM-V/CGM-S",
        description=(
            "Evaluate a model file on its own train/validation/test split of a dataset CSV "
            "(rows it was not trained on are reported as 'unseen', rows training set aside for "
            "a drag <= 0 as 'left_out') and on extra datasets, "
            "beside CGM-V and CGM-S taken as predictions of fem_drag. Optionally write PNG "
            "figures: parity plots, the training curve and relative-error box plots by d/D."
        ),
    )
    p.add_argument(
        "--model", type=Path, default=None, help="model file (default: the shipped model)"
    )
    p.add_argument("--data", type=Path, required=True, help="dataset CSV the model was trained on")
    p.add_argument(
        "--extra",
        type=Path,
        action="append",
        default=[],
        metavar="CSV",
        help="another dataset CSV evaluated as a whole (repeatable)",
    )
    p.add_argument("--figures", type=Path, default=None, metavar="DIR", help="write PNGs here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout only")
    return p


def write_figures(model, evaluation, folder: Path) -> list[str]:
    """PNG figures of an evaluation; returns their paths."""
    from dragnet.ann._figures import plot_band_errors, plot_parity, plot_training_curve

    folder.mkdir(exist_ok=True)  # its parent must exist (checked by run)
    out, stems = [], set()
    for name, s in evaluation.sets.items():
        if name in ("train", "val"):
            continue
        stem = "".join(c if c.isalnum() or c in "._-" else "-" for c in name)  # portable
        while stem in stems:  # two names alike but for the replaced characters
            stem += "_"
        stems.add(stem)
        out.append(str(plot_parity(s, folder / f"parity_{stem}.png")))
        out.append(str(plot_band_errors(s, folder / f"band_errors_{stem}.png")))
    if model.history is not None and "epoch" in model.history:
        best = int(model.metadata.get("training", {}).get("best_epoch", -1))
        out.append(str(plot_training_curve(model.history, best, folder / "training_curve.png")))
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet evaluate``."""
    from dragnet.ann._data import read_training_csv
    from dragnet.ann._evaluate import evaluate_model
    from dragnet.ann._model import load_model

    for opt, path in [("--data", args.data)] + [("--extra", e) for e in args.extra]:
        if not path.is_file():
            raise ValueError(f"{opt}={str(path)!r}: no such file")
    if args.model is not None and not args.model.is_file():
        raise ValueError(f"--model={str(args.model)!r}: no such file")
    if args.figures is not None and args.figures.exists() and not args.figures.is_dir():
        raise ValueError(f"--figures={str(args.figures)!r} exists and is not a directory")
    if args.figures is not None and not args.figures.expanduser().resolve().parent.is_dir():
        raise ValueError(
            f"--figures={str(args.figures)!r}: directory "
            f"{str(args.figures.expanduser().resolve().parent)!r} does not exist"
        )
    try:
        model = load_model(args.model)
    except FileNotFoundError as err:
        raise ValueError(str(err)) from None
    data = read_training_csv(args.data, features=model.feature_names)
    extra = {}
    for e in args.extra:
        name = e.stem
        while name in extra or name in ("train", "val", "test", "left_out", "unseen", "all"):
            name += "_"
        extra[name] = read_training_csv(e, features=model.feature_names)
    ev = evaluate_model(model, data, extra)
    figures = write_figures(model, ev, args.figures) if args.figures is not None else []
    meta = model.metadata.get("data", {})
    same_file = data.sha256 == meta.get("sha256")
    # the same rows in a file that changed otherwise (e.g. a column added to the schema);
    # training leaves out the rows with a nonpositive target
    from dragnet.ann._data import case_ids_sha256

    left_out = set(meta.get("nonpositive_target_left_out") or ())
    used = [c for c in data.case_ids if c not in left_out]
    same_cases = case_ids_sha256(used) == meta.get("case_ids_sha256")
    if args.json:
        print_json(
            {
                "model": str(args.model) if args.model else "default",
                "data": str(args.data),
                "data_sha256": data.sha256,
                "same_data_as_training": same_file,
                "same_cases_as_training": same_cases,
                "evaluation": ev.as_dict(),
                "figures": figures,
            }
        )
        return 0
    if same_file:
        same = "the training data"
    elif same_cases:
        same = "the training data's cases; the file differs from the one trained on"
    else:
        same = "not the training data"
    print(f"model {args.model or 'default'} on {args.data} ({data.y.size} rows; {same})")
    print(ev.table())
    for f in figures:
        print(f"wrote {f}")
    return 0
