"""Mesh noise seen through a symmetry: cases that the x <-> z swap maps onto each other.

    .venv/bin/python benchmarks/swap_pairs.py [SOURCE ...] [--transform xz|y|xz+y]

Swapping x and z maps a unit cell of each packing onto another (``dragnet.dataset.swap_pairs``),
and the Table 5.1 grid holds both cells of many such pairs; a cell on the plane x = z maps onto
itself. Each cell is meshed on its own, so the pairs measure the part of the mesh error that
changes with the placement (precision), not a bias that all cells of one resolution share.
Printed per packing and SOURCE (a sweep folder, read record by record, or a consolidated CSV;
default: the committed ``data/table51.csv`` (``production``; most of its SC cells are images,
so it holds few pairs of solved records), ``data/v2/table51.csv`` (``production-v2``) and
``data/v1/table51.csv`` (``production-v1``)): the
pairs found, the median, 95th percentile and largest |fem_drag(a) / fem_drag(b) - 1| (median
over the pairs with |fem_drag| > 1e-4, away from the near-stagnant corners), and the
transverse mismatch max(|Fx(a) - Fz(b)|, |Fz(a) - Fx(b)|) / |F(a)|, largest and how many above
2 %, over the pairs and over the cells on x = z (Fx = Fz).

``--transform y``: the same for the mirror image in y = L/2 with the flow reversed (Stokes
flow is reversible: ``dragnet.dataset._symmetry``), which takes (x, y, z) to (x, L - y, z)
and (Fx, Fy, Fz) to (-Fx, Fy, -Fz); its own images are the cells on y = L/2 (Fx = Fz = 0).
``xz+y``: both. Only pairs of solved records count (``swap_pairs(..., reflected=False)``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from dragnet.dataset import map_force, swap_pairs

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ["data/table51.csv", "data/v2/table51.csv", "data/v1/table51.csv"]


def rows_of(source: Path) -> list[dict]:
    """The ``ok`` rows of a sweep folder or a consolidated CSV."""
    from dragnet.dataset import read_dataset_csv, scan_records

    rows = list(scan_records(source)[0].values()) if source.is_dir() else read_dataset_csv(source)
    return [r for r in rows if r["status"] == "ok"]


def transverse(a: dict, b: dict, transform: str = "xz") -> float:
    """Largest transverse component of F(b) - map(F(a)), relative to |F(a)|."""
    size = math.hypot(a["fem_fx"], a["fem_fy"], a["fem_fz"])
    fx, _, fz = map_force((a["fem_fx"], a["fem_fy"], a["fem_fz"]), transform)
    return max(abs(b["fem_fx"] - fx), abs(b["fem_fz"] - fz)) / size


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sources", nargs="*", default=DEFAULT)
    ap.add_argument("--transform", choices=("xz", "y", "xz+y"), default="xz")
    args = ap.parse_args(argv)
    t = args.transform
    selfs = {"xz": "on x = z", "y": "y = L/2", "xz+y": "own img"}[t]
    print(f"# map {t}: pairs of solved records")
    print(
        f"{'source':36s} {'pk':4s} {'pairs':>5s} {'median':>7s} {'95 %':>7s} {'max':>7s}"
        f" {'transv. max (>2 %)':>18s} {selfs:>8s} {'transv. max (>2 %)':>18s}"
    )
    for src in args.sources:
        rows = rows_of(ROOT / src)
        pairs = swap_pairs(rows, include_self=True, reflected=False, transform=t)
        for pk in ("SC", "BCC", "FCC"):
            two = [(a, b) for a, b in pairs if a["packing"] == pk and a is not b]
            one = [(a, b) for a, b in pairs if a["packing"] == pk and a is b]
            if not two and not one:
                continue
            rel = np.abs([a["fem_drag"] / b["fem_drag"] - 1 for a, b in two])
            away = [
                abs(a["fem_drag"] / b["fem_drag"] - 1) for a, b in two if abs(a["fem_drag"]) > 1e-4
            ]
            t2 = np.array([transverse(a, b, t) for a, b in two] or [np.nan])
            t1 = np.array([transverse(a, b, t) for a, b in one] or [np.nan])
            print(
                f"{src:36s} {pk:4s} {len(two):5d} {100 * np.median(away or [np.nan]):6.3f}%"
                f" {100 * np.percentile(rel, 95) if len(rel) else np.nan:6.3f}%"
                f" {100 * rel.max() if len(rel) else np.nan:6.3f}%"
                f" {100 * np.nanmax(t2):9.2f}% ({int(np.sum(t2 > 0.02)):3d})"
                f" {len(one):8d} {100 * np.nanmax(t1):9.2f}% ({int(np.sum(t1 > 0.02)):3d})"
            )
    print(
        "# |r| = |fem_drag(a) / fem_drag(b) - 1|; transverse mismatch relative to |F(a)|; "
        f"{selfs}: cells mapped onto themselves"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
