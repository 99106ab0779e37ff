"""Mirror planes against the whole cell: the same dataset cases solved both ways.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/compare_mirror.py [--per-packing 20]
        [--whole data/sweeps/table51-v2] [--out data/sweeps/mirror-check] [--workers 1]

Draws ``--per-packing`` cases (seeded) of each packing among the ``ok`` records of the sweep
folder ``--whole`` that were solved on the whole cell and have a mirror plane
(:meth:`dragnet.unitcells.UnitCell.mirror_planes`), solves them again with
``dragnet generate --symmetry`` settings into ``--out`` (resumable: a re-run solves only what
is missing) and prints, per packing, ``fem_drag(mirror) / fem_drag(whole) − 1`` (median, 5–95 %,
max) with the cells and wall time of both. The figures say whether a dataset may mix records
solved either way (``Sweep(symmetry=True)``): the difference must stay well inside the
discretisation error of the records' resolution (``production-v2``: median 0.32 %, worst
1.04 %, ``benchmarks/results/convergence-production-current.md``; ``production``: median
0.15 %, worst 0.56 %, ``benchmarks/results/convergence-production-next-current.md``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def pick(whole: Path, per_packing: int, seed: int = 0) -> list:
    """Seeded sample of the whole-cell ``ok`` records of ``whole`` that have a mirror plane."""
    from dragnet.dataset import scan_records
    from dragnet.unitcells import GridCase, UnitCell

    good, _ = scan_records(whole)
    by_packing: dict[str, list] = {}
    for cid in sorted(good):
        r = good[cid]
        if r.get("status") != "ok" or r.get("mirror", "none") != "none":
            continue
        if r.get("reflected_from"):  # an image, not a solve of its own cell
            continue
        case = GridCase(cid, r["packing"], r["d"], r["x"], r["y"], r["z"])
        if any(UnitCell(case.params(clearance=r["clearance"])).mirror_planes()):
            by_packing.setdefault(r["packing"], []).append(case)
    rng = np.random.default_rng(seed)
    out = []
    for pk in sorted(by_packing):
        cases = by_packing[pk]
        # the first n of a seeded permutation: a larger --per-packing extends the sample
        out += [cases[i] for i in rng.permutation(len(cases))[:per_packing]]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--whole", default="data/sweeps/table51-v2", help="sweep folder (whole cell)")
    ap.add_argument("--out", default="data/sweeps/mirror-check", help="folder of the mirror solves")
    ap.add_argument("--per-packing", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--no-solve", action="store_true", help="only compare what --out holds")
    args = ap.parse_args(argv)
    from dragnet.dataset import Sweep, scan_records

    whole, out = ROOT / args.whole, ROOT / args.out
    good, _ = scan_records(whole)
    cases = pick(whole, args.per_packing, args.seed)
    if not args.no_solve:
        first = good[cases[0].case_id] if cases else {}
        Sweep(
            out,
            cases,
            resolution=first.get("resolution", "production"),
            clearance=first.get("clearance", 2e-5),
            workers=args.workers,
            progress=None,
            symmetry=True,
        ).run()
    half, _ = scan_records(out)
    print(
        f"# {args.out} (mirror planes) against {args.whole} (whole cell): "
        f"{args.per_packing} cases per packing drawn with seed {args.seed}"
    )
    print(
        f"{'pk':4s} {'n':>3s} {'median':>8s} {'5 %':>8s} {'95 %':>8s} {'max |r|':>8s}"
        f" {'cells half/whole':>16s} {'wall s half/whole':>18s}  planes"
    )
    for pk in ("SC", "BCC", "FCC"):
        pairs = [
            (half[c.case_id], good[c.case_id])
            for c in cases
            if c.packing == pk and half.get(c.case_id, {}).get("status") == "ok"
        ]
        if not pairs:
            continue
        r = np.array([h["fem_drag"] / w["fem_drag"] - 1 for h, w in pairs])
        q = np.percentile(r, [5, 50, 95])
        cells = np.median([h["n_cells"] / w["n_cells"] for h, w in pairs])
        wall = [np.median([p[k]["wall_time_s"] for p in pairs]) for k in (0, 1)]
        planes = sorted({h["mirror"] for h, _ in pairs})
        print(
            f"{pk:4s} {len(r):3d} {100 * q[1]:+7.3f}% {100 * q[0]:+7.3f}% {100 * q[2]:+7.3f}%"
            f" {100 * np.abs(r).max():7.3f}% {cells:16.2f} {wall[0]:8.1f}/{wall[1]:<9.1f}"
            f"  {','.join(planes)}"
        )
    print("# r = fem_drag(mirror) / fem_drag(whole) - 1; cells: median ratio; wall: medians")
    return 0


if __name__ == "__main__":
    sys.exit(main())
