"""How the small-sphere drag and the surface balance depend on the skeleton's surface mesh alone.

The convergence study (``convergence_study.py``) refines the whole size field at once, so an
error of the skeleton's resolution and one of the small sphere's can cancel between levels
(its SC and BCC cases report observed orders of 6-13, clamped to 6). This study refines only
``h_large``, the element size on the large spheres (``MeshParams.packing_h_large`` of the
packing × ``--factors``), with every other setting at ``production-v2`` (named
``production`` when this study ran), on the SC and BCC cases of that study. Per case and
factor it prints the small-sphere drag (variational, / ΔP·L²), its
change from the ``production-v2`` drag, the surface-integral balance error, the permeability, dofs
and wall time; then the observed order in ``h_large`` of the three finest factors, the
extrapolated drag and the error of each factor against it (the skeleton part of the
discretisation error, which the convergence study's estimate misses) where the sequence
converges monotonically at an observed order, else each factor's change to the finest one.
Not quite the skeleton alone: the small sphere's element size is ``min(d / small_n, h_large)``
and the gap sizes follow ``h_large``, so where ``d > small_n · h_large · factor`` (here
4.8 mm × factor: SC-open-dmax, d = 3.6 mm, at the factors below 0.75) the small sphere is
refined too.

Each solve is appended to ``--jsonl`` (one line per case and factor, written whole and
flushed), and a rerun skips those already there: resumable.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/skeleton_resolution.py \\
        [--cases SC-mid BCC-dmax] [--factors 0.8 0.6 0.45] \\
        [--jsonl benchmarks/results/skeleton_resolution.jsonl] \\
        [--out benchmarks/results/skeleton_resolution.txt]
    .venv/bin/python benchmarks/skeleton_resolution.py --report-only   # table from the JSONL
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from convergence_study import CASES  # noqa: E402


def _mesh_params(packing: str, factor: float):
    from dragnet.unitcells import RESOLUTIONS

    # the study's base: the settings named "production" when it ran (production-v2 since)
    base = RESOLUTIONS["production-v2"]
    f = dict(base.packing_h_large)
    f[packing] = f.get(packing, 1.0) * factor
    return replace(base, packing_h_large=tuple(sorted(f.items())))


def _base_key() -> dict:
    """The base settings the factors apply to (a row of other settings is not reused)."""
    import dataclasses

    from dragnet.unitcells import RESOLUTIONS

    return json.loads(json.dumps(dataclasses.asdict(RESOLUTIONS["production-v2"])))


def grid_cases(ids) -> list[tuple]:
    """(name, packing, d, pos) of Table 5.1 cases of ``data/table51.csv`` by case id."""
    import csv

    with open(ROOT / "data" / "table51.csv", newline="") as f:
        rows = {r["case_id"]: r for r in csv.DictReader(f)}
    out = []
    for cid in ids:
        if cid not in rows:
            raise SystemExit(f"--grid-cases: {cid!r} is not a case of data/table51.csv")
        r = rows[cid]
        out.append(
            (cid, r["packing"], float(r["d"]), (float(r["x"]), float(r["y"]), float(r["z"])))
        )
    return out


def solve_one(name: str, packing: str, d: float, pos, factor: float) -> dict:
    """One case at one h_large factor (the cell as the convergence study builds it)."""
    from dragnet.stokes import StokesParams, solve
    from dragnet.unitcells import UnitCell

    cell = UnitCell.from_params(packing, d=d, center=pos, clearance=2e-5)
    t0 = time.perf_counter()
    res = solve(cell, _mesh_params(packing, factor), StokesParams(solver="auto"))
    return {
        "name": name,
        "packing": packing,
        "d": d,
        "pos": list(pos),
        "factor": factor,
        "drag": res.small_drag_normalized,
        "balance_error": res.balance_error,
        "balance_error_variational": res.balance_error_variational,
        "permeability": res.permeability,
        "n_cells": res.mesh.n_cells,
        "n_dofs": res.n_dofs,
        "iterations": res.solver.iterations,
        "residual": res.solver.residual,
        "solver": res.solver.kind,
        "wall_time_s": time.perf_counter() - t0,
        "date": datetime.date.today().isoformat(),
        "base": _base_key(),
    }


def _load(path: Path) -> list[dict]:
    """Rows of ``path`` computed at the ``production-v2`` settings (their ``base``)."""
    if not path.exists():
        return []
    base = _base_key()
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a crash: solved again
            continue
        if row.get("base") == base:
            rows.append(row)
    return rows


def report(rows: list[dict], header: list[str]) -> list[str]:
    """The table and, per case with three factors below 1, the extrapolation in h_large."""
    from dragnet.stokes._convergence import ORDER_RANGE, SAFETY_OBSERVED, _extrapolate

    lines = list(header)
    lines.append(
        f"{'case':22s} {'factor':>6s} {'dofs':>8s} {'drag':>13s} {'vs prod.':>8s} "
        f"{'surface bal.':>12s} {'permeability':>12s} {'wall s':>7s}"
    )
    by_case: dict[str, dict[float, dict]] = {}
    for r in rows:
        by_case.setdefault(r["name"], {})[r["factor"]] = r
    known = [c[0] for c in CASES]
    order = [c for c in known if c in by_case] + sorted(c for c in by_case if c not in known)
    summary = []
    for name in order:
        lv = by_case[name]
        ref = lv.get(1.0)
        for f in sorted(lv, reverse=True):
            r = lv[f]
            rel = f"{100 * (r['drag'] / ref['drag'] - 1):+7.2f}%" if ref else f"{'-':>8s}"
            lines.append(
                f"{name:22s} {f:6.2f} {r['n_dofs']:8d} {r['drag']:13.6e} {rel} "
                f"{100 * r['balance_error']:11.2f}% {r['permeability']:12.5e} "
                f"{r['wall_time_s']:7.1f}"
            )
        fs = sorted(lv, reverse=True)
        if len(fs) >= 3:
            finest = lv[fs[-1]]["drag"]
            f1, f2, f3 = fs[-3:]
            d1, d2, d3 = (lv[f]["drag"] for f in (f1, f2, f3))
            p, pe, behaviour, d_inf = _extrapolate(d1, d2, d3, f1 / f2, f2 / f3, 2.0, *ORDER_RANGE)
            # Richardson only on a monotone, converging sequence with an observed order in
            # range; otherwise (the drag rising then falling by a few 0.1 %) an assumed order
            # extrapolates noise: report the change to the finest level instead
            usable = behaviour == "converging" and pe == p
            diffs = ", ".join(
                f"{100 * (lv[f]['drag'] / finest - 1):+.2f}% (x{f:.2f})" for f in fs[:-1]
            )
            if usable:
                errs = {f: abs(lv[f]["drag"] / d_inf - 1) for f in fs}
                lines.append(
                    f"    order in h_large {p:.2f} ({behaviour}), extrapolated {d_inf:.6e}; "
                    f"error / GCI (x{SAFETY_OBSERVED:g}): "
                    + ", ".join(
                        f"{100 * e:.2f} / {100 * SAFETY_OBSERVED * e:.2f}% (x{f:.2f})"
                        for f, e in errs.items()
                    )
                )
                if 1.0 in errs:
                    summary.append((name, errs[1.0], True))
            else:
                lines.append(
                    f"    no usable order ({behaviour}, observed {p:.2f}): change to the finest "
                    f"level x{fs[-1]:.2f}: {diffs}"
                )
                if 1.0 in lv:
                    summary.append((name, abs(lv[1.0]["drag"] / finest - 1), False))
    if summary:
        e = [t[1] for t in summary]
        rough = [t[0] for t in summary if not t[2]]
        lines.append(
            "skeleton part of the production-v2 drag's error (extrapolated, or the change to the "
            f"finest level where no order is usable): median {100 * statistics.median(e):.2f} %, "
            f"worst {100 * max(e):.2f} % ({max(summary, key=lambda t: t[1])[0]}) over "
            f"{len(e)} cases"
            + (f"; change to the finest level: {', '.join(rough)}" if rough else "")
        )
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--cases", nargs="+", help="names of convergence_study.CASES (default: the SC and BCC ones)"
    )
    ap.add_argument(
        "--grid-cases",
        nargs="+",
        default=[],
        metavar="CASE_ID",
        help="also these data/table51.csv cases (solved on the whole cell)",
    )
    ap.add_argument("--factors", type=float, nargs="+", default=[0.8, 0.6, 0.45])
    ap.add_argument(
        "--jsonl", type=Path, default=ROOT / "benchmarks/results/skeleton_resolution.jsonl"
    )
    ap.add_argument("--out", type=Path, help="also write the report here")
    ap.add_argument("--report-only", action="store_true", help="solve nothing")
    args = ap.parse_args(argv)
    for f in args.factors:
        if not 0 < f <= 1:
            raise SystemExit(f"--factors: {f} is not in (0, 1]")
    names = [c[0] for c in CASES]
    for n in args.cases or []:
        if n not in names:
            raise SystemExit(f"--cases: {n!r} is not one of {names}")
    if args.grid_cases and not args.cases:
        cases = []
    else:
        cases = [c for c in CASES if (c[0] in args.cases if args.cases else c[1] in ("SC", "BCC"))]
    cases += grid_cases(args.grid_cases)
    factors = [1.0, *sorted({f for f in args.factors if f != 1.0}, reverse=True)]
    done = {(r["name"], r["factor"]) for r in _load(args.jsonl)}
    if not args.report_only:
        args.jsonl.parent.mkdir(parents=True, exist_ok=True)
        for name, packing, d, pos in cases:
            for f in factors:
                if (name, f) in done:
                    continue
                row = solve_one(name, packing, d, pos, f)
                with args.jsonl.open("a") as fh:  # one whole line per solve
                    fh.write(json.dumps(row) + "\n")
                    fh.flush()
                    os.fsync(fh.fileno())
                print(
                    f"{name} x{f:.2f}: drag {row['drag']:.6e}, balance "
                    f"{100 * row['balance_error']:.2f} %, {row['n_dofs']} dofs, "
                    f"{row['wall_time_s']:.0f} s",
                    flush=True,
                )
    wanted = {c[0] for c in cases}
    rows = [r for r in _load(args.jsonl) if r["name"] in wanted or args.report_only]
    header = [
        "# OMP_NUM_THREADS=1 .venv/bin/python benchmarks/skeleton_resolution.py "
        + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)),
        f"# {datetime.date.today()}, {platform.platform()}; production-v2 settings with h_large "
        "× factor on the case's packing; drag = small-sphere drag / (ΔP L²), variational",
    ]
    lines = report(rows, header)
    print("\n".join(lines))
    if args.out:
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text("\n".join(lines) + "\n")
        os.replace(tmp, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
