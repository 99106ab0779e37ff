"""``dragnet demo``: the whole chain on a small embedded default.

A few random small-sphere cases of each packing are solved with the FEM (a resumable sweep at
``coarse`` resolution), consolidated into a dataset CSV, a 7-20-20-1 network is trained on
them, and :func:`dragnet.dem_hook.predict_drag` computes the drag on the fines of a BCC
assembly with that network and with the shipped default model. Prints a summary, writes
``OUT/demo.png`` (parity plot of the demo network, drag of the assembly's fines) and keeps every
intermediate file in ``OUT``. Re-running reuses the solved cases.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

from dragnet._io import save_figure
from dragnet.unitcells import RESOLUTIONS

from ._common import add_command, is_root, print_json, stdout_to_stderr

__all__ = ["DEMO", "register", "run", "bcc_assembly"]

log = logging.getLogger(__name__)

#: The embedded default (SI units).
DEMO = {
    "cases_per_packing": 8,
    "seed": 0,
    "resolution": "coarse",
    "clearance": 2e-5,
    "assembly_cells": 3,  # BCC assembly of 3 x 3 x 3 unit cells, L = 0.01 m
    "fines_per_cell": 40,
    "pressure_gradient": (0.0, -1.0e4, 0.0),  # Pa/m: flow along +y, hydraulic gradient ~ 1
    "max_epochs": 300,
}


def _plain(rst: str) -> str:
    """A docstring paragraph as plain text for --help (no reST roles or literals)."""
    import re

    text = re.sub(r":\w+:`~?([^`]+)`", r"\1()", rst.replace("\n", " "))
    return text.replace("``", "'")


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``demo`` subcommand."""
    p = add_command(
        subparsers,
        "demo",
        run,
        help="run the whole chain at small size: FEM cases -> dataset -> network -> "
        "predict_drag on an assembly",
        description=_plain(__doc__.split("\n\n")[1]),
    )
    p.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="working folder (default: out/demo)"
    )
    p.add_argument(
        "--cases",
        type=int,
        default=DEMO["cases_per_packing"],
        metavar="N",
        help=f"random FEM cases per packing (default {DEMO['cases_per_packing']}, >= 4)",
    )
    p.add_argument(
        "--resolution",
        choices=tuple(RESOLUTIONS),
        default=DEMO["resolution"],
        help="mesh resolution of the FEM cases (default: coarse)",
    )
    p.add_argument("--workers", type=int, default=2, help="FEM worker processes (default 2)")
    p.add_argument("--seed", type=int, default=DEMO["seed"], help="seed of cases and training")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout only")
    return p


def bcc_assembly(cells: int, fines_per_cell: int, seed: int = 0, clearance: float = 2e-5):
    """A BCC skeleton of ``cells^3`` unit cells (L = 0.01 m) with random valid fines.

    Fines take the diameters and (cell-frame) positions of the BCC Table 5.1 ranges, placed by
    the unit-cell placement rules. Returns ``positions (N, 3)``, ``radii (N,)`` and the mask of
    the fines.
    """
    from dragnet.unitcells import TABLE51, CellParams, UnitCell, touching_radius

    L = 0.01
    R = touching_radius("BCC", L)
    ijk = np.stack(np.meshgrid(*[np.arange(cells + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
    corners = ijk * L
    body = (ijk[np.all(ijk < cells, axis=1)] + 0.5) * L
    coarse = np.concatenate([corners, body])
    rng = np.random.default_rng(seed)
    spec = TABLE51["BCC"]
    lo = np.array([spec[k][0] for k in "dxyz"])
    hi = np.array([spec[k][2] for k in "dxyz"])
    skel = UnitCell(CellParams("BCC", clearance=clearance))
    fines = []
    for c in np.stack(np.meshgrid(*[np.arange(cells)] * 3, indexing="ij"), -1).reshape(-1, 3):
        got = 0
        while got < fines_per_cell:
            draw = rng.uniform(lo, hi, size=(4 * fines_per_cell, 4))
            ok = draw[skel.valid_mask(draw[:, 1:], draw[:, 0] / 2)]
            for d, x, y, z in ok:
                p = np.array([x, y, z]) + c * L
                # fines must not overlap each other either
                if all(np.linalg.norm(p - q[:3]) > (d + q[3]) / 2 + clearance for q in fines):
                    fines.append(np.array([*p, d]))
                    got += 1
                    if got == fines_per_cell:
                        break
    fines = np.array(fines)
    positions = np.concatenate([coarse, fines[:, :3]])
    radii = np.concatenate([np.full(len(coarse), R), fines[:, 3] / 2])
    is_fine = np.r_[np.zeros(len(coarse), bool), np.ones(len(fines), bool)]
    return positions, radii, is_fine


def _generate(args, out: Path) -> dict:
    from dragnet.dataset import Sweep, consolidate, random_cases

    cases = []
    for i, pk in enumerate(("SC", "BCC", "FCC")):
        cases += random_cases(args.cases, pk, seed=args.seed + i, clearance=DEMO["clearance"])
    sweep = Sweep(
        out / "dataset",
        cases,
        resolution=args.resolution,
        workers=args.workers,
        clearance=DEMO["clearance"],
        progress=None,  # a bar when stderr is a terminal (stdout stays pure JSON)
        stdout_to_stderr=True,
    )
    s = sweep.run()
    cons = consolidate(out / "dataset", out / "dataset.csv")
    return {
        "cases": len(cases),
        "ok": cons.ok,
        "failed": cons.failed,
        "csv": cons.csv,
        "balance_error_max": s.balance_error.get("max"),
    }


def _train(args, out: Path) -> tuple[dict, object, object]:
    from dragnet.ann import train_from_csv

    tm = train_from_csv(out / "dataset.csv", seed=args.seed, max_epochs=DEMO["max_epochs"])
    tm.model.save(out / "model.npz")
    ev = tm.evaluation
    rec = {"model": str(out / "model.npz"), "seconds": tm.seconds, "rows": int(tm.data.y.size)}
    for name, s in ev.sets.items():
        rec[f"{name}_r2"] = s.metrics["network"].r2
        rec[f"{name}_r2_cgm_s"] = s.metrics["cgm_s"].r2
    return rec, tm.model, ev


def _predict(args, model) -> tuple[dict, dict]:
    from dragnet.dem_hook import predict_drag

    pos, rad, fine = bcc_assembly(DEMO["assembly_cells"], DEMO["fines_per_cell"], args.seed)
    grad = np.array(DEMO["pressure_gradient"])
    kw = dict(box_size="BCC", targets=fine, return_info=True, out_of_range="cgm_s")
    t0 = time.perf_counter()
    f_demo, info_demo = predict_drag(pos, rad, grad, model=model, **kw)
    t_demo = time.perf_counter() - t0
    f_ship, info_ship = predict_drag(pos, rad, grad, **kw)
    rec = {
        "particles": len(pos),
        "fines": int(fine.sum()),
        "pressure_gradient_Pa_per_m": grad.tolist(),
        "seconds": t_demo,
        "demo_model": {
            "n_network": info_demo.n_network,
            "n_out_of_range": info_demo.n_out_of_range,
            "total_fines_drag_N": float(f_demo[fine, 1].sum()),
        },
        "shipped_model": {
            "n_network": info_ship.n_network,
            "n_out_of_range": info_ship.n_out_of_range,
            "total_fines_drag_N": float(f_ship[fine, 1].sum()),
        },
    }
    arrays = {"d": 2 * rad[fine], "demo": f_demo[fine, 1], "shipped": f_ship[fine, 1]}
    return rec, arrays


def _figure(path: Path, ev, arrays) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    s = ev.sets["all"]
    for name, mark in (("cgm_v", "v"), ("cgm_s", "s"), ("network", "o")):
        ax.loglog(s.y_true, s.predictions[name], mark, ms=4, label=name, alpha=0.8)
    lim = [min(s.y_true.min(), 1e-6), max(s.y_true.max(), 1e-1)]
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.set_ylim(lim)
    ax.set_xlabel("FEM drag / (ΔP L²)")
    ax.set_ylabel("predicted")
    ax.set_title("demo network on its dataset")
    ax.legend()
    ax = fig.add_subplot(1, 2, 2)
    ax.loglog(arrays["d"] * 1e3, arrays["demo"], ".", label="demo network")
    ax.loglog(arrays["d"] * 1e3, arrays["shipped"], ".", label="shipped network", alpha=0.6)
    ax.set_xlabel("fine diameter [mm]")
    ax.set_ylabel("drag along the flow [N]")
    ax.set_title("predict_drag on a BCC assembly")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet demo``."""
    if args.cases < 4:
        raise ValueError(f"--cases={args.cases} must be >= 4 (the network needs >= 10 rows)")
    if args.workers < 1:
        raise ValueError(f"--workers={args.workers} must be >= 1")
    if not 0 <= args.seed < 2**32 - 2:  # seeds SEED, SEED+1, SEED+2
        raise ValueError(f"--seed={args.seed} must be in [0, 2**32 - 2)")
    from dragnet.dataset import SweepLocked

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"out": str(out), "timings_s": {}}

    def stage(msg):  # progress on stderr, in --json mode too
        if is_root():
            print(f"dragnet demo: {msg}", file=sys.stderr, flush=True)

    with stdout_to_stderr(args.json):
        t0 = time.perf_counter()
        stage(
            f"[1/3] solving {3 * args.cases} FEM cases at {args.resolution} resolution "
            f"({args.workers} worker(s); solved cases in {out / 'dataset'} are reused) ..."
        )
        try:
            summary["dataset"] = _generate(args, out)
        except SweepLocked as e:
            print(f"dragnet demo: error: {e}", file=sys.stderr)
            return 3  # as dragnet generate (EXIT_LOCKED)
        summary["timings_s"]["generate"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        stage(f"[2/3] training the 7-20-20-1 network on {summary['dataset']['csv']} ...")
        summary["training"], model, ev = _train(args, out)
        summary["timings_s"]["train"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        stage("[3/3] predict_drag on a BCC assembly with the demo and the shipped networks ...")
        summary["predict_drag"], arrays = _predict(args, model)
        summary["timings_s"]["predict"] = time.perf_counter() - t0
        _figure(out / "demo.png", ev, arrays)
        summary["figure"] = str(out / "demo.png")
    if is_root():
        print_json(summary) if args.json else print(format_summary(summary), flush=True)
    return 0


def format_summary(s: dict) -> str:
    """Human-readable summary of a demo run."""
    d, t, p = s["dataset"], s["training"], s["predict_drag"]
    tt = " + ".join(f"{k} {v:.0f} s" for k, v in s["timings_s"].items())
    lines = [
        f"dataset: {d['ok']} of {d['cases']} FEM cases ok -> {d['csv']}",
        f"network: trained on {t['rows']} rows in {t['seconds']:.1f} s -> {t['model']}; "
        f"R² on all rows {t['all_r2']:.4f} (CGM-S {t['all_r2_cgm_s']:.4f})",
        f"predict_drag: {p['fines']} fines among {p['particles']} particles, "
        f"grad p = {p['pressure_gradient_Pa_per_m']} Pa/m, {p['seconds'] * 1e3:.1f} ms",
    ]
    for k in ("demo_model", "shipped_model"):
        m = p[k]
        lines.append(
            f"  {k.replace('_', ' ')}: network drag on {m['n_network']} fines, "
            f"{m['n_out_of_range']} outside its training range (CGM-S fallback); "
            f"total drag on the fines {m['total_fines_drag_N']:.4g} N"
        )
    lines += [f"figure: {s['figure']}", f"time: {tt}"]
    return "\n".join(lines)
