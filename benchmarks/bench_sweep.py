"""Sweep throughput: cases per hour with 1 and 2 local workers.

Runs the same random cases (seeded, all three packings) through `dragnet.dataset.Sweep` into a
fresh temporary folder once per worker count, and prints cases per hour (wall clock, including
worker start-up and the records' writes).

    .venv/bin/python benchmarks/bench_sweep.py [--cases 6] [--resolution production]
        [--workers 1 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    from dragnet.dataset import Sweep, random_cases

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", type=int, default=6, help="cases per run (default 6)")
    ap.add_argument("--resolution", default="production")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    per = -(-args.cases // 3)
    cases = []
    for i, pk in enumerate(("SC", "BCC", "FCC")):
        cases += random_cases(per, pk, seed=args.seed + i, clearance=2e-5)
    cases = cases[: args.cases]
    rows = []
    for w in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = Sweep(Path(tmp) / "ds", cases, resolution=args.resolution, workers=w).run()
            wall = time.perf_counter() - t0
        rows.append(
            dict(workers=w, cases=len(cases), ok=s.done, wall_s=wall, per_hour=3600 * s.done / wall)
        )
        r = rows[-1]
        print(
            f"{w} worker(s): {r['ok']}/{r['cases']} {args.resolution} cases in {wall:.0f} s "
            f"-> {r['per_hour']:.0f} cases/hour",
            flush=True,
        )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
