"""Mesh-convergence study on representative Table 5.1 cases: picks the production resolution.

For each case, solves on levels scale = coarsest / ratio**k of a base MeshParams and reports
the observed order, the Richardson-extrapolated small-sphere drag and the estimated error of
each level (dragnet.stokes.convergence_study). Writes JSON + a Markdown table.

    .venv/bin/python benchmarks/convergence_study.py --out benchmarks/results/convergence
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

from dragnet.stokes import ConvergenceLevel, StokesParams, analyse_levels, convergence_study
from dragnet.unitcells import RESOLUTIONS, UnitCell

#: How the levels are made: ``MeshParams.scale`` multiplies the whole size field, the growth
#: term included (geometrically similar meshes). Results stored without this key scaled the
#: surface, gap and bulk sizes only (before 2026-12-14) and are not reused.
REFINEMENT = "similar"

# all three packings, smallest and largest diameters, constrictions and open pores
CASES = [
    ("SC-open-dmin", "SC", 1e-4, (0.005, 0.005, 0.005)),
    ("SC-constriction-dmin", "SC", 1e-4, (0.005, 0.0075, 0.005)),
    ("SC-near-sphere-dmin", "SC", 1e-4, (0.0075, 0.005, 0.005)),
    ("SC-open-dmax", "SC", 3.6e-3, (0.005, 0.005, 0.005)),
    ("SC-mid", "SC", 1.0e-3, (0.0055, 0.006, 0.0055)),
    ("BCC-open-dmin", "BCC", 1e-4, (0.005, 0.001, 0.001)),
    ("BCC-dmax", "BCC", 1.6e-3, (0.005, 0.001, 0.001)),
    # a throat: the third-nearest sphere surface 1.15 mm away (the tightest d = 0.5 mm grid case)
    ("BCC-constriction", "BCC", 5e-4, (0.002, 0.009, 0.005)),
    ("FCC-open-dmin", "FCC", 1e-4, (0.005, 0.005, 0.005)),
    ("FCC-dmax", "FCC", 1.1e-3, (0.005, 0.005, 0.005)),
    ("FCC-tetra", "FCC", 4e-4, (0.0025, 0.0025, 0.0025)),
]


def _progress(name):
    def report(lv):
        print(
            f"  {name} scale {lv.scale:.3f}: {lv.n_dofs} dofs drag {lv.drag:.6e}",
            file=sys.stderr,
            flush=True,
        )

    return report


def analyse(rec: dict):
    """The estimate of a stored study, recomputed from its levels (:func:`analyse_levels`)."""
    levels = [ConvergenceLevel(**lv) for lv in rec["levels"]]
    if rec.get("refine", "all") == "skeleton":  # h_large alone: the nominal ratios
        return analyse_levels(levels, ratios=(rec["ratio"], rec["ratio"]))
    return analyse_levels(levels)


def summarise(records) -> list[str]:
    """Markdown table of studies: order, extrapolation, Richardson error and GCI per level."""
    lines = [
        "| case | d [m] | observed order (used; behaviour) | effective ratios | extrapolated "
        "drag | est. error / GCI per level (scale) | dofs at 1.0 |",
        "|---|---|---|---|---|---|---|",
    ]
    err1, gci1 = [], []
    for r in records:
        st = analyse(r)
        used = f" ({st.order_used:.2g}; {st.behaviour})" if st.assumed_order else ""
        errs = ", ".join(
            f"{100 * x.error_estimate:.2f} / {100 * x.gci:.2f}% ({x.scale:.2f})" for x in st.levels
        )
        p1 = next((x for x in st.levels if abs(x.scale - 1.0) < 1e-9), None)
        if p1:
            err1.append(p1.error_estimate)
            gci1.append(p1.gci)
        ratios = ", ".join(f"{v:.3f}" for v in st.ratios)
        lines.append(
            f"| {r['name']} | {r['d']:.4g} | {st.order:.2f}{used} | {ratios} "
            f"| {st.extrapolated:.5e} | {errs} | {p1.n_dofs if p1 else '-'} |"
        )
    if err1:
        lines += [
            "",
            f"scale 1.0: median est. error {100 * statistics.median(err1):.2f} %, worst "
            f"{100 * max(err1):.2f} %; GCI median {100 * statistics.median(gci1):.2f} %, worst "
            f"{100 * max(gci1):.2f} % over {len(err1)} cases",
        ]
    return lines


def load_studies(folders) -> dict[str, dict]:
    """Stored studies by case name (later folders override cases of the same name)."""
    recs = {}
    for folder in folders:
        for path in sorted(Path(folder).glob("*.json")):
            rec = json.loads(path.read_text())
            if "levels" in rec:
                recs[rec["name"]] = rec
    return recs


def reanalyse(folders, out=None) -> int:
    """Summarise stored studies (later folders override cases of the same name)."""
    recs = load_studies(folders)
    text = "\n".join(
        [
            "Reanalysed with the effective refinement ratios and the GCI "
            f"(`benchmarks/convergence_study.py --reanalyse {' '.join(map(str, folders))}`)",
            "",
            *summarise(recs.values()),
        ]
    )
    if out:
        Path(out).write_text(text + "\n")
    print(text)
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/convergence"))
    ap.add_argument("--cases", nargs="*", help="names of CASES to run (default: all)")
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--ratio", type=float, default=1.3)
    ap.add_argument("--coarsest", type=float, default=1.69)
    ap.add_argument(
        "--base", default="production", choices=tuple(RESOLUTIONS), help="resolution studied"
    )
    ap.add_argument(
        "--reanalyse",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="solve nothing: summarise the studies stored in these folders (later ones win)",
    )
    ap.add_argument("--summary-out", type=Path, help="with --reanalyse: also write it here")
    args = ap.parse_args(argv)
    if args.reanalyse:
        return reanalyse(args.reanalyse, args.summary_out)
    args.out.mkdir(parents=True, exist_ok=True)
    base = RESOLUTIONS[args.base]
    rows = []
    for name, packing, d, pos in CASES:
        if args.cases and name not in args.cases:
            continue
        path = args.out / f"{name}.json"
        if path.exists():  # resumable, for the same base settings only
            rec = json.loads(path.read_text())
            # (compared as JSON: per-packing factors are tuples here, lists once stored)
            mine = json.loads(json.dumps(dataclasses.asdict(base)))
            if rec.get("refinement") != REFINEMENT or rec.get("base") != mine:
                raise SystemExit(
                    f"{path} was computed with other base settings or refinement "
                    f"({rec.get('base')}, {rec.get('refinement')}), not those of --base "
                    f"{args.base}; use another --out"
                )
            rows.append(rec)
            continue
        try:
            cell = UnitCell.from_params(packing, d=d, center=pos, clearance=2e-5)
        except ValueError as err:
            print(f"{name}: skipped ({err})", file=sys.stderr)
            continue
        t0 = time.perf_counter()
        st = convergence_study(
            cell,
            base,
            args.levels,
            args.ratio,
            args.coarsest,
            StokesParams(solver="direct"),
            progress=_progress(name),
        )
        rec = {
            "name": name,
            "packing": packing,
            "d": d,
            "pos": pos,
            "order": st.order,
            "assumed_order": st.assumed_order,
            "order_used": st.order_used,
            "effective_ratios": list(st.ratios),
            "behaviour": st.behaviour,
            "safety_factor": st.safety_factor,
            "extrapolated": st.extrapolated,
            "levels": [dataclasses.asdict(lv) for lv in st.levels],
            "base": dataclasses.asdict(base),
            "refinement": REFINEMENT,
            "wall_time_s": time.perf_counter() - t0,
        }
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(rec, indent=1))
        os.replace(tmp, path)
        rows.append(rec)
        print(
            f"{name}: order {st.order:.2f}, errors "
            + ", ".join(f"{100 * lv.error_estimate:.2f}%" for lv in st.levels),
            flush=True,
        )
    lines = [f"base `{args.base}`: {base}", "", *summarise(rows)]
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
