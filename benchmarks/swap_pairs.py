"""Mesh noise seen through a symmetry: cases that the x <-> z swap maps onto each other.

    .venv/bin/python benchmarks/swap_pairs.py [SOURCE ...]

Swapping x and z maps a unit cell of each packing onto another (the skeleton and its necks
are symmetric, the flow runs along y and the x and z faces carry the same condition), and the
Table 5.1 grid holds both cells of many such pairs. Each cell is meshed on its own, so the two
drags differ by two independent discretisation errors. Printed per packing and SOURCE (a sweep
folder, read record by record, or a consolidated CSV; default: the recompute
``data/sweeps/table51-v2`` and the committed ``data/table51.csv``): the pairs found, the median,
95th percentile and largest |fem_drag(a) / fem_drag(b) - 1|, and the largest transverse
mismatch max(|Fx(a) - Fz(b)|, |Fz(a) - Fx(b)|) / |F(a)|.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ["data/sweeps/table51-v2", "data/table51.csv"]


def rows_of(source: Path) -> list[dict]:
    """The ``ok`` rows of a sweep folder or a consolidated CSV."""
    from dragnet.dataset import read_dataset_csv, scan_records

    rows = list(scan_records(source)[0].values()) if source.is_dir() else read_dataset_csv(source)
    return [r for r in rows if r["status"] == "ok"]


def swap_pairs(rows: list[dict]) -> list[tuple[dict, dict]]:
    """Pairs of rows whose cells the x <-> z swap maps onto each other."""

    def key(r, x, z):
        return (r["packing"], round(r["d"], 10), round(x, 10), round(r["y"], 10), round(z, 10))

    by_key = {key(r, r["x"], r["z"]): r for r in rows}
    pairs = []
    for r in rows:
        other = by_key.get(key(r, r["z"], r["x"]))
        if other is not None and r["case_id"] < other["case_id"]:
            pairs.append((r, other))
    return pairs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sources", nargs="*", default=DEFAULT)
    args = ap.parse_args(argv)
    print(
        f"{'source':36s} {'pk':4s} {'pairs':>5s} {'median':>7s} {'95 %':>7s} {'max':>7s}"
        f" {'transverse max':>14s}"
    )
    for src in args.sources:
        pairs = swap_pairs(rows_of(ROOT / src))
        for pk in ("SC", "BCC", "FCC"):
            sel = [(a, b) for a, b in pairs if a["packing"] == pk]
            if not sel:
                continue
            rel = np.abs([a["fem_drag"] / b["fem_drag"] - 1 for a, b in sel])
            tr = max(
                max(abs(a["fem_fx"] - b["fem_fz"]), abs(a["fem_fz"] - b["fem_fx"]))
                / math.hypot(a["fem_fx"], a["fem_fy"], a["fem_fz"])
                for a, b in sel
            )
            print(
                f"{src:36s} {pk:4s} {len(sel):5d} {100 * np.median(rel):6.3f}%"
                f" {100 * np.percentile(rel, 95):6.3f}% {100 * rel.max():6.3f}% {100 * tr:13.3f}%"
            )
    print("# |r| = |fem_drag(a) / fem_drag(b) - 1| over the pairs; transverse: relative to |F(a)|")
    return 0


if __name__ == "__main__":
    sys.exit(main())
