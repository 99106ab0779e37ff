"""predict_drag of this checkout against an older revision, timed in alternation.

The machines here change speed by up to ~1.7x within an hour (other tenants of the host), so
two ``bench_predict.py`` runs taken at different times do not compare. This script exports
``--rev`` (``git archive``) into a temporary directory, builds its C kernel there, and then
times the same ``predict_drag`` calls in both trees, one fresh process per measurement, the
trees taking turns (``--rounds`` each). For each case it prints the least wall time of each
tree over all rounds and their ratio: the speed-up of this checkout over ``--rev``.

Cases: the assembly of ``bench_predict.py`` (N ≈ 1e5, flow along -y, policy "clip", default
model), all particles as targets or only the small ones, on 1 and 2 kernel threads.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_predict_vs_rev.py --rev 437262f \
        [--rounds 5] [--n 100000] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
root, n, repeat = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
sys.path[:0] = [root, root + "/benchmarks"]
import numpy as np
import dragnet
assert dragnet.__file__.startswith(root), dragnet.__file__
from bench_predict import assembly, bench_model
from dragnet.dem_hook import predict_drag
x, r = assembly(n)
model, _ = bench_model()
small = np.flatnonzero(r < 0.5 * r.max())
out = {}
for th in (1, 2):
    for name, tg in (("all", None), ("small", small)):
        kw = dict(model=model, out_of_range="clip", threads=th, targets=tg)
        f = predict_drag(x, r, (0.0, -100.0, 0.0), **kw)
        best = float("inf")
        for _ in range(repeat):
            t = time.perf_counter()
            predict_drag(x, r, (0.0, -100.0, 0.0), **kw)
            best = min(best, time.perf_counter() - t)
        out[f"{name} threads={th}"] = [best, float(np.abs(f).sum())]
print(json.dumps(dict(n=len(x), cases=out)))
"""


def export(rev: str, dest: Path) -> None:
    """``git archive rev`` into ``dest`` and build its kernel there."""
    arc = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arc, check=True)
    env = dict(os.environ, PYTHONPATH=str(dest))
    subprocess.run(
        [sys.executable, "-m", "dragnet.dem_hook._ckernel"],
        cwd=dest,
        env=env,
        check=True,
        capture_output=True,
    )


def measure(root: Path, n: int, repeat: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    p = subprocess.run(
        [sys.executable, "-c", _CHILD, str(root), str(n), str(repeat)],
        cwd=root,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rev", required=True, help="git revision to compare with")
    ap.add_argument("--rounds", type=int, default=5, help="turns of each tree (5)")
    ap.add_argument("--repeat", type=int, default=3, help="calls per case and turn (3)")
    ap.add_argument("--n", type=int, default=100_000, help="particles (default 1e5)")
    ap.add_argument("--out", type=Path, help="also write the report to this file")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.repeat < 1 or args.n < 100:
        ap.error("--rounds and --repeat must be >= 1 and --n >= 100")
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    dirty = subprocess.run(
        ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no", "dragnet"],
        capture_output=True,
        text=True,
    ).stdout.strip()
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_predict import cpu_speed

    cpu0 = cpu_speed()
    best = {"old": {}, "new": {}}
    check = {"old": {}, "new": {}}
    with tempfile.TemporaryDirectory(prefix="dragnet-rev-") as tmp:
        old = Path(tmp)
        export(args.rev, old)
        n = None
        for k in range(args.rounds):
            for tag, root in (("old", old), ("new", ROOT)):
                res = measure(root, args.n, args.repeat)
                n = res["n"]
                for case, (t, fsum) in res["cases"].items():
                    best[tag][case] = min(best[tag].get(case, float("inf")), t)
                    check[tag][case] = fsum
            print(f"round {k + 1}/{args.rounds} done", file=sys.stderr)
    lines = [
        "$ " + " ".join([os.path.relpath(sys.executable), *sys.argv]),
        f"# {platform.node()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
        f"this checkout {head}{' (modified)' if dirty else ''} against {args.rev}; N = {n}; "
        f"least wall time over {args.rounds} alternating turns x {args.repeat} calls; tanh in "
        f"cache {cpu0:.2f} -> {cpu_speed():.2f} ns/element (calibration of bench_predict.py, "
        "before -> after)",
        f"{'case':<18} {'old s':>8} {'new s':>8} {'speed-up':>9} {'new particles/s':>16} "
        f"{'|F| sums agree':>15}",
    ]
    for case in best["new"]:
        o, w = best["old"][case], best["new"][case]
        a, b = check["old"][case], check["new"][case]
        agree = abs(a - b) <= 1e-9 * abs(a)
        lines.append(
            f"{case:<18} {o:>8.4f} {w:>8.4f} {o / w:>8.2f}x {n / w:>16.3g} "
            f"{'yes' if agree else f'NO ({a:.6g} vs {b:.6g})':>15}"
        )
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
