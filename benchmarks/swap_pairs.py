"""Mesh noise seen through a symmetry: cases that the x <-> z swap maps onto each other.

    .venv/bin/python benchmarks/swap_pairs.py [SOURCE ...]

Swapping x and z maps a unit cell of each packing onto another (``dragnet.dataset.swap_pairs``),
and the Table 5.1 grid holds both cells of many such pairs; a cell on the plane x = z maps onto
itself. Each cell is meshed on its own, so the pairs measure the part of the mesh error that
changes with the placement (precision), not a bias that all cells of one resolution share.
Printed per packing and SOURCE (a sweep folder, read record by record, or a consolidated CSV;
default: the committed ``data/table51.csv`` (``production``) and ``data/v1/table51.csv``
(``production-v1``)): the
pairs found, the median, 95th percentile and largest |fem_drag(a) / fem_drag(b) - 1| (median
over the pairs with |fem_drag| > 1e-4, away from the near-stagnant corners), and the
transverse mismatch max(|Fx(a) - Fz(b)|, |Fz(a) - Fx(b)|) / |F(a)|, largest and how many above
2 %, over the pairs and over the cells on x = z (Fx = Fz).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from dragnet.dataset import swap_pairs

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ["data/table51.csv", "data/v1/table51.csv"]


def rows_of(source: Path) -> list[dict]:
    """The ``ok`` rows of a sweep folder or a consolidated CSV."""
    from dragnet.dataset import read_dataset_csv, scan_records

    rows = list(scan_records(source)[0].values()) if source.is_dir() else read_dataset_csv(source)
    return [r for r in rows if r["status"] == "ok"]


def transverse(a: dict, b: dict) -> float:
    """max(|Fx(a) - Fz(b)|, |Fz(a) - Fx(b)|) / |F(a)|."""
    size = math.hypot(a["fem_fx"], a["fem_fy"], a["fem_fz"])
    return max(abs(a["fem_fx"] - b["fem_fz"]), abs(a["fem_fz"] - b["fem_fx"])) / size


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sources", nargs="*", default=DEFAULT)
    args = ap.parse_args(argv)
    print(
        f"{'source':36s} {'pk':4s} {'pairs':>5s} {'median':>7s} {'95 %':>7s} {'max':>7s}"
        f" {'transv. max (>2 %)':>18s} {'on x = z':>5s} {'transv. max (>2 %)':>18s}"
    )
    for src in args.sources:
        rows = rows_of(ROOT / src)
        pairs = swap_pairs(rows, include_self=True, reflected=False)
        for pk in ("SC", "BCC", "FCC"):
            two = [(a, b) for a, b in pairs if a["packing"] == pk and a is not b]
            one = [(a, b) for a, b in pairs if a["packing"] == pk and a is b]
            if not two and not one:
                continue
            rel = np.abs([a["fem_drag"] / b["fem_drag"] - 1 for a, b in two])
            away = [
                abs(a["fem_drag"] / b["fem_drag"] - 1) for a, b in two if abs(a["fem_drag"]) > 1e-4
            ]
            t2 = np.array([transverse(a, b) for a, b in two] or [np.nan])
            t1 = np.array([transverse(a, b) for a, b in one] or [np.nan])
            print(
                f"{src:36s} {pk:4s} {len(two):5d} {100 * np.median(away or [np.nan]):6.3f}%"
                f" {100 * np.percentile(rel, 95) if len(rel) else np.nan:6.3f}%"
                f" {100 * rel.max() if len(rel) else np.nan:6.3f}%"
                f" {100 * np.nanmax(t2):9.2f}% ({int(np.sum(t2 > 0.02)):3d})"
                f" {len(one):8d} {100 * np.nanmax(t1):9.2f}% ({int(np.sum(t1 > 0.02)):3d})"
            )
    print(
        "# |r| = |fem_drag(a) / fem_drag(b) - 1|; transverse mismatch relative to |F(a)|; "
        "on x = z: cells mapped onto themselves"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
