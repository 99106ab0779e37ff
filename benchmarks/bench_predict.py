"""Throughput of ``dragnet.dem_hook.predict_drag`` (particles per second, features and network).

Assembly: coarse spheres (D = 5 mm) on a jittered simple-cubic lattice of spacing 1.02 D, and
``--fines-per-pore`` fine spheres (d/D uniform in [0.05, 0.3]) in each pore of that lattice,
placed clear of the coarse ones; N counts both. Flow along +y, |∇p| = 100 Pa/m, default box
rule ("SC": side 2 D), threshold 0.5, policy "clip" (so that the network runs on every small
particle). The network is the default model if one is shipped, otherwise a random 7-20-20-1
DragModel with the same cost. Each size is timed ``--repeat`` times for each thread count of
the C kernel (``--threads``, default 1 and the default count); the run with the least wall time
is reported, so run it on an otherwise idle machine. The last line of each count repeats the
largest size with ``targets`` = the small particles (a fixed skeleton: no large-particle boxes),
and "far" the largest size with one more fine 500 m away (the C kernel sums groups separated
by empty gaps apart: the split costs ~17 ms at N = 1e5, where one grid over the whole bounding
box cost seconds). The "small" rows divide all N by the time, though only the fines get forces.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_predict.py [--sizes 1000 10000 100000]
        [--threads 1 2] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

D = 5e-3


def assembly(n_total: int, fines_per_pore: int = 1, seed: int = 0):
    """Positions (N, 3) and radii (N,) of a jittered SC skeleton with fines in its pores."""
    rng = np.random.default_rng(seed)
    per = 1 + fines_per_pore
    m = max(2, round((n_total / per) ** (1 / 3)))
    s = 1.02 * D
    g = np.arange(m) * s
    coarse = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    coarse = coarse + rng.uniform(-0.005 * D, 0.005 * D, coarse.shape)
    pores = coarse[np.all(coarse < g[-1] - 0.1 * s, axis=1)] + 0.5 * s
    fines = np.repeat(pores, fines_per_pore, axis=0)
    rf = rng.uniform(0.025, 0.15, len(fines)) * D
    # the pore centre is 0.883 D from the coarse centres: keep fines clear of them
    fines = fines + rng.uniform(-0.15, 0.15, fines.shape) * D
    x = np.vstack([coarse, fines])
    r = np.concatenate([np.full(len(coarse), 0.5 * D), rf])
    return x[:n_total], r[:n_total]


def bench_model():
    """The default model, or a random DragModel of the same shape (same cost)."""
    from dragnet.ann import DragModel, MinMaxMap, load_model
    from dragnet.dem_hook import FEATURE_NAMES

    try:
        return load_model(None), "default model"
    except (FileNotFoundError, OSError, ValueError):
        pass
    rng = np.random.default_rng(1)
    sizes = [7, 20, 20, 1]
    pairs = zip(sizes[:-1], sizes[1:], strict=True)
    layers = [(rng.normal(size=(o, i)), rng.normal(size=o)) for i, o in pairs]
    lo = np.array([0.0, 0.0, 0.0, 0.0, -0.01, -0.01, -0.01])
    hi = np.array([1.0, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01])
    model = DragModel(
        feature_names=FEATURE_NAMES,
        layers=layers,
        activations=("tanh", "tanh", "logistic"),
        input_map=MinMaxMap(lo, hi),
        target_map=MinMaxMap([0.0], [0.1], 0.1, 0.9),
        target_transform="none",
        input_min=lo,
        input_max=hi,
        length_scale=0.01,
    )
    return model, "random 7-20-20-1 DragModel (no default model shipped)"


def machine_speed() -> float:
    """ns per element of a float64 multiply of 1e7 elements (to compare machines)."""
    a = np.random.default_rng(0).random(10**7)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        _ = a * a
        best = min(best, time.perf_counter() - t)
    return best / a.size * 1e9


def cpu_speed() -> float:
    """ns per element of ``np.tanh`` on 1e5 float64 in cache (compute-bound; the VMs here drift
    by up to ~2x in this figure within an hour, and ``predict_drag`` with it)."""
    a = np.random.default_rng(0).random(10**5)
    out = np.empty_like(a)
    best = np.inf
    for _ in range(20):
        t = time.perf_counter()
        for _ in range(10):
            np.tanh(a, out=out)
        best = min(best, (time.perf_counter() - t) / 10)
    return best / a.size * 1e9


def kernel_name() -> str:
    """Which box-sum implementation ``predict_drag`` uses here (``DRAGNET_KERNEL``)."""
    from dragnet.dem_hook import _ckernel

    try:
        return "C kernel" if _ckernel.load() is not None else "numpy"
    except (RuntimeError, ValueError) as e:
        return f"unavailable ({e})"


def run(
    sizes, repeat: int, fines_per_pore: int, model, targets: str = "all", threads: int = 1
) -> list[dict]:
    """Best-of-``repeat`` (by wall time) wall and CPU seconds of one ``predict_drag`` call."""
    from dragnet.dem_hook import predict_drag

    rows = []
    for n in sizes:
        x, r = assembly(n, fines_per_pore)
        if targets == "far":  # one more fine 500 m away (a particle thrown out of the packing)
            x, r = np.vstack([x, [[500.0, 300.0, 0.0]]]), np.r_[r, r.min()]
        tg = None if targets in ("all", "far") else np.flatnonzero(r < 0.5 * r.max())
        best = None
        for _ in range(repeat):
            t, c = time.perf_counter(), time.process_time()
            _, info = predict_drag(
                x,
                r,
                (0.0, -100.0, 0.0),
                model=model,
                out_of_range="clip",
                targets=tg,
                return_info=True,
                threads=threads,
            )
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            if best is None or wall < best[0]:
                best = (wall, cpu, info)
        wall, cpu, info = best
        tm = info.timings
        rows.append(
            dict(
                n=len(x),
                small=info.n_small,
                large=info.n_large,
                net=info.n_network,
                wall=wall,
                cpu=cpu,
                share_features=tm["features"] / tm["total"],
                share_network=tm["network"] / tm["total"],
                targets=targets,
                threads=threads,
            )
        )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fines-per-pore", type=int, default=1)
    ap.add_argument(
        "--threads",
        type=int,
        nargs="+",
        default=None,
        help="thread counts of the C kernel to time (default: 1 and the default count)",
    )
    ap.add_argument("--out", type=Path, default=None, help="also write the report to this file")
    ap.add_argument(
        "--yade-hook",
        action="store_true",
        help="then run benchmarks/bench_yade_hook.py (the hook's share of a DEM step at N = 1e4 "
        "fines, k = 10) in a subprocess: YADE stays out of this process",
    )
    args = ap.parse_args(argv)

    model, what = bench_model()
    x, r = assembly(2000, args.fines_per_pore)  # warm-up (imports, caches)
    from dragnet.dem_hook import predict_drag

    predict_drag(x, r, (0.0, -100.0, 0.0), model=model)
    from dragnet.dem_hook._ckernel import threads as default_threads

    counts = args.threads or sorted({1, default_threads()})
    cpu0 = cpu_speed()
    rows = []
    for t in counts:
        rows += run(args.sizes, args.repeat, args.fines_per_pore, model, threads=t)
        rows += run(
            args.sizes[-1:], args.repeat, args.fines_per_pore, model, targets="small", threads=t
        )
        rows += run(
            args.sizes[-1:], args.repeat, args.fines_per_pore, model, targets="far", threads=t
        )
    lines = [
        "$ " + " ".join([os.path.relpath(sys.executable), *sys.argv]),
        f"# {platform.node()} {platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f}; python {platform.python_version()}, numpy {np.__version__}; "
        f"float64 multiply {machine_speed():.2f} ns/element, tanh in cache {cpu0:.2f} -> "
        f"{cpu_speed():.2f} ns/element (before -> after the timings)",
        f"# model: {what}; fines per pore: {args.fines_per_pore}; best of {args.repeat} (by wall "
        f"time); box sums: {kernel_name()}",
        "# particles/s = N / wall seconds (meaningful on an otherwise idle machine), per CPU s =",
        "# N / CPU seconds of all threads; the split is the share of wall time in the boxes of",
        "# small and large particles (features: one pass) and in the network (with range checks)",
        f"{'threads':>7} {'N':>8} {'small':>7} {'large':>7} {'targets':>7} {'wall s':>8} "
        f"{'CPU s':>8} {'particles/s':>12} {'per CPU s':>10} {'features':>8} {'network':>8}",
    ]
    for w in rows:
        lines.append(
            f"{w['threads']:>7} {w['n']:>8} {w['small']:>7} {w['large']:>7} {w['targets']:>7} "
            f"{w['wall']:>8.3f} {w['cpu']:>8.3f} {w['n'] / w['wall']:>12.3g} "
            f"{w['n'] / w['cpu']:>10.3g} {w['share_features']:>8.1%} "
            f"{w['share_network']:>8.1%}"
        )
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    if args.yade_hook:
        import subprocess

        hook = Path(__file__).with_name("bench_yade_hook.py")
        env = dict(os.environ, OMP_NUM_THREADS="1")
        return subprocess.run(
            [sys.executable, str(hook), "--fines", "10000", "--every", "10"], env=env
        ).returncode
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
