"""``dragnet convergence``: one case on successively refined meshes."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from dragnet.unitcells import RESOLUTIONS

from ._common import add_command, cell_record, is_root, print_json, stdout_to_stderr
from ._mesh import add_cell_arguments, cell_from_args

__all__ = ["register", "run"]


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``convergence`` subcommand."""
    p = add_command(
        subparsers,
        "convergence",
        run,
        help="mesh-convergence study of the small-sphere drag (observed order, Richardson, GCI)",
    )
    add_cell_arguments(p)
    g = p.add_argument_group("study")
    g.add_argument(
        "--base",
        choices=tuple(RESOLUTIONS),
        default="production",
        help="resolution whose sizes are scaled",
    )
    g.add_argument("--levels", type=int, default=3, help="number of mesh levels (>= 3)")
    g.add_argument("--ratio", type=float, default=1.3, help="refinement ratio between levels")
    g.add_argument(
        "--coarsest",
        type=float,
        default=1.69,
        help="size factor of the coarsest level relative to --base",
    )
    g.add_argument(
        "--refine",
        choices=("all", "skeleton"),
        default="all",
        help="all: the whole size field (similar meshes); skeleton: only the large spheres' "
        "element size h_large, to isolate the skeleton's part of the error",
    )
    g.add_argument(
        "--mode",
        choices=("cell", "periodic"),
        default="cell",
        help="boundary conditions (see 'dragnet solve --help')",
    )
    g.add_argument("--json", action="store_true", help="print one JSON object on stdout only")
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet convergence``."""
    from dragnet.stokes import StokesParams, convergence_study

    if not (0 < args.coarsest < float("inf")):
        raise ValueError(f"--coarsest={args.coarsest} must be a size factor > 0")
    cell = cell_from_args(args)

    def progress(lv):
        if is_root():
            print(
                f"  level {'scale' if args.refine == 'all' else 'h_large x'}={lv.scale:.3f}: "
                f"{lv.n_dofs} dofs, drag {lv.drag:.6e}, "
                f"{lv.wall_time_s:.1f} s",
                file=sys.stderr,
                flush=True,
            )

    with stdout_to_stderr(args.json):
        st = convergence_study(
            cell,
            args.base,
            args.levels,
            args.ratio,
            args.coarsest,
            StokesParams(mode=args.mode),
            progress=progress,
            refine=args.refine,
        )
    if not is_root():
        return 0
    rec = {
        **cell_record(cell),
        "mode": args.mode,
        "refine": args.refine,
        "base": args.base,
        "base_params": dataclasses.asdict(RESOLUTIONS[args.base]),
        "ratio": args.ratio,
        "coarsest": args.coarsest,
        "order": st.order,
        "assumed_order": st.assumed_order,
        "order_used": st.order_used,
        "effective_ratios": list(st.ratios),  # the nominal ones with --refine skeleton
        "behaviour": st.behaviour,
        "safety_factor": st.safety_factor,
        "extrapolated": st.extrapolated,
        "levels": [dataclasses.asdict(lv) for lv in st.levels],
    }
    if args.json:
        print_json(rec)
        return 0
    used = "" if not st.assumed_order else f" (used {st.order_used:.3g}: {st.behaviour})"
    print(
        f"observed order {st.order:.3g}{used}, effective ratios "
        + " and ".join(f"{r:.3f}" for r in st.ratios)
        + f", extrapolated normalised drag {st.extrapolated:.6e}"
    )
    label = "scale" if args.refine == "all" else "h_large x"
    for lv in st.levels:
        print(
            f"  {label} {lv.scale:.3f}: {lv.n_cells} cells, {lv.n_dofs} dofs, drag {lv.drag:.6e}"
            f", est. error {100 * lv.error_estimate:.2f} % (GCI {100 * lv.gci:.2f} %), "
            f"balance {lv.balance_error:.2e}"
        )
    return 0
