"""What a dataset holds and what it cost, per packing: the figures data/README.md quotes.

    .venv/bin/python benchmarks/dataset_stats.py [SOURCE ...] [--json]

SOURCE is a consolidated CSV or a sweep folder (read record by record); default: the committed
``data/table51.csv``, ``data/random_holdout.csv`` and ``data/random_select.csv``. Printed per
source and packing: the ok rows; how many were solved and how many are images of a solved
cell (``reflected_from``, ``dragnet generate --reflect``); the solved ones by the mirror planes
they were solved on (``mirror``: none, x, z, xz) with the median ``wall_time_s`` of each
kind; the worker-hours of all solves; the surface-integral balance error (median, max) and
the largest variational one; the largest residual; how many drags are not positive (or not
numbers); the median unknowns of the whole-cell solves. Missing values are left out; a figure
no row has prints as "-".
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from swap_pairs import rows_of  # noqa: E402  (the ok rows of a folder or a CSV)

DEFAULT = ["data/table51.csv", "data/random_holdout.csv", "data/random_select.csv"]


def _values(rows, key) -> list[float]:
    """The finite numbers of one column (a CSV's empty cells read as None)."""
    out = []
    for r in rows:
        v = r.get(key)
        if isinstance(v, int | float) and math.isfinite(v):
            out.append(float(v))
    return out


def _median(values):
    return statistics.median(values) if values else None


def stats(rows: list[dict]) -> dict:
    """The figures of one packing's rows (None where no row has the value)."""
    solved = [r for r in rows if not r.get("reflected_from")]
    by_mirror = {}
    for r in solved:
        by_mirror.setdefault(r.get("mirror") or "none", []).append(r)
    balance = _values(solved, "balance_error")
    variational = _values(solved, "balance_error_variational")
    residual = _values(solved, "residual")
    return {
        "ok": len(rows),
        "solved": len(solved),
        "images": len(rows) - len(solved),
        "mirror": {
            k: {"n": len(v), "median_wall_s": _median(_values(v, "wall_time_s"))}
            for k, v in sorted(by_mirror.items())
        },
        "worker_hours": sum(_values(solved, "wall_time_s")) / 3600,
        "balance_median": _median(balance),
        "balance_max": max(balance, default=None),
        "balance_variational_max": max(variational, default=None),
        "residual_max": max(residual, default=None),
        # a drag that is not a finite number counts too: it is no usable label
        "nonpositive_drags": len(rows) - sum(v > 0 for v in _values(rows, "fem_drag")),
        "median_dofs_whole": _median(_values(by_mirror.get("none", []), "n_dofs")),
        "resolutions": sorted({str(r.get("resolution")) for r in rows}),
    }


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    return "-" if value is None else format(scale * value, spec)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", nargs="*", type=Path, help="CSV files or sweep folders")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    sources = args.sources or [ROOT / p for p in DEFAULT]
    out = {}
    for src in sources:
        if not src.exists():
            print(f"{src}: not found", file=sys.stderr)
            return 2
        rows = rows_of(src)
        packs = sorted({r["packing"] for r in rows}, key=("SC", "BCC", "FCC").index)
        # names relative to the repository, so that the results file reads the same anywhere
        full = src.resolve()
        name = full.relative_to(ROOT) if full.is_relative_to(ROOT) else src
        out[str(name)] = {p: stats([r for r in rows if r["packing"] == p]) for p in packs}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for src, per in out.items():
        print(f"{src}")
        for p, s in per.items():
            mirror = ", ".join(
                f"{k} {v['n']} ({_fmt(v['median_wall_s'], '.1f')} s)"
                for k, v in s["mirror"].items()
            )
            print(
                f"  {p:<3} ok {s['ok']:5d} = solved {s['solved']} + images {s['images']}; "
                f"solved on planes (median wall time): {mirror or '-'}; "
                f"{s['worker_hours']:.1f} worker-h; balance median "
                f"{_fmt(s['balance_median'], '.2f', 100)} %, max "
                f"{_fmt(s['balance_max'], '.2f', 100)} %, variational max "
                f"{_fmt(s['balance_variational_max'], '.1e')}; residual max "
                f"{_fmt(s['residual_max'], '.1e')}; drag <= 0: {s['nonpositive_drags']}; "
                f"median unknowns whole {_fmt(s['median_dofs_whole'], '.0f')}; "
                f"{'/'.join(s['resolutions'])}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
