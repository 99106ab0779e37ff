"""How the recomputed drags differ from those of another resolution, per packing.

    .venv/bin/python benchmarks/compare_resolutions.py [--pairs NEW=OLD ...] [--json]

Each pair matches the solved ``ok`` records of a sweep folder (``NEW``, read record by record,
so a sweep under way needs no consolidation; images of solved records, ``reflected_from``, are
left out, since they repeat their source) with the rows of a consolidated CSV (``OLD``) by
``case_id``. Printed per pair and packing: how many cases matched (of the rows of ``OLD``), the
median and the 5–95 % range of ``fem_drag_new / fem_drag_old − 1``, and the surface-integral and
variational balance errors of the new records. The defaults compare the recompute at
``production`` (``data/sweeps/*-v3``, consolidated into ``data/*.csv``) with the
``production-v2`` CSVs kept in ``data/v2/``, and that one (``data/sweeps/*-v2``) with the
``production-v1`` CSVs in ``data/v1/``; these are the figures quoted in ``data/README.md`` and
the README.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PAIRS = [
    f"data/sweeps/{name}-{new}=data/{old}/{name}.csv"
    for new, old in (("v3", "v2"), ("v2", "v1"))
    for name in ("table51", "random_holdout", "random_select")
]


def compare(new_dir: Path, old_csv: Path) -> list[dict]:
    """Rows of the comparison of one sweep folder with one CSV, one per packing."""
    import pandas as pd

    from dragnet.dataset import scan_records

    good, _ = scan_records(new_dir)
    # images of solved records (``--reflect``) repeat their source: solved records only
    new = pd.DataFrame(
        [r for r in good.values() if r.get("status") == "ok" and not r.get("reflected_from")]
    )
    if new.empty:
        return []
    old = pd.read_csv(old_csv)
    old = old[old.status == "ok"].set_index("case_id")
    rows = []
    for packing, grp in new.groupby("packing", sort=True):
        both = grp[grp.case_id.isin(old.index)]
        ratio = both.fem_drag.to_numpy() / old.loc[both.case_id, "fem_drag"].to_numpy() - 1
        q = np.percentile(ratio, [5, 50, 95]) if len(ratio) else [np.nan] * 3
        rows.append(
            {
                "new": str(new_dir),
                "old": str(old_csv),
                "packing": packing,
                "n_new": int(len(grp)),
                "n_matched": int(len(both)),
                "n_old": int((old.packing == packing).sum()),
                "resolutions_new": sorted(set(grp.resolution)),
                "ratio_p05": float(q[0]),
                "ratio_median": float(q[1]),
                "ratio_p95": float(q[2]),
                "ratio_absmax": float(np.abs(ratio).max()) if len(ratio) else float("nan"),
                "balance_surface_median": float(grp.balance_error.median()),
                "balance_surface_max": float(grp.balance_error.max()),
                "balance_variational_max": float(grp.balance_error_variational.max()),
            }
        )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", nargs="+", default=DEFAULT_PAIRS, metavar="NEW=OLD")
    ap.add_argument("--json", action="store_true", help="one JSON list instead of the table")
    args = ap.parse_args(argv)
    rows = []
    for pair in args.pairs:
        new, sep, old = pair.partition("=")
        if not sep:
            ap.error(f"--pairs entries are NEW_DIR=OLD_CSV, got {pair!r}")
        new_p, old_p = ROOT / new, ROOT / old
        if not new_p.is_dir():
            ap.error(f"{new_p} is not a sweep folder")
        if not old_p.is_file():
            ap.error(f"{old_p} is not a CSV file")
        rows += compare(new_p, old_p)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(
        f"{'new folder':32s} {'pk':4s} {'done':>11s} {'median':>7s} {'5 %':>7s} {'95 %':>7s}"
        f" {'max |r|':>7s} {'surf. bal. med/max':>18s} {'var. max':>8s}"
    )
    for r in rows:
        name = Path(r["new"]).relative_to(ROOT) if Path(r["new"]).is_absolute() else r["new"]
        print(
            f"{str(name):32s} {r['packing']:4s} {r['n_matched']:5d}/{r['n_old']:<5d}"
            f" {100 * r['ratio_median']:+6.2f}% {100 * r['ratio_p05']:+6.2f}%"
            f" {100 * r['ratio_p95']:+6.2f}% {100 * r['ratio_absmax']:6.2f}%"
            f" {100 * r['balance_surface_median']:8.2f}%/{100 * r['balance_surface_max']:.2f}%"
            f" {r['balance_variational_max']:8.1e}"
        )
    print(
        "# ratio r = fem_drag(new) / fem_drag(old) - 1 over the cases in both; done = matched/old"
        " (solved records only: images of solved records, reflected_from, are left out)"
    )
    for r in rows:
        # the CSVs round the values (~1e-13): a copied record is not bit-identical to its row
        if r["n_matched"] and r["ratio_absmax"] < 1e-9:
            print(
                f"# {Path(r['new']).name} {r['packing']}: the old CSV's drags (|r| <= "
                f"{r['ratio_absmax']:.0e}: records copied, not recomputed)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
