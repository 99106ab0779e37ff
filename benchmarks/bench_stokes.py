"""Seconds per case, iterations and peak memory of production Stokes solves (one core).

Each case runs in its own process (one OpenMP/BLAS thread) so that its peak resident memory
is its own. Prints a table; ``--json`` prints the records.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_stokes.py [--resolution production]
        [--symmetry]

``--symmetry`` solves each cell on the part its mirror planes x = L/2, z = L/2 leave
(``StokesParams(symmetry=True)``; cells not symmetric there are solved whole).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CASES = [
    ("SC", 1e-3, (0.005, 0.005, 0.005)),
    ("SC", 1e-4, (0.005, 0.0075, 0.005)),
    ("SC", 3.6e-3, (0.005, 0.005, 0.005)),
    ("BCC", 1e-3, (0.005, 0.001, 0.001)),
    ("BCC", 1e-4, (0.003, 0.005, 0.001)),
    ("FCC", 5e-4, (0.005, 0.005, 0.005)),
    ("FCC", 1e-4, (0.0025, 0.0025, 0.0025)),
]

_CHILD = r"""
import json, resource, sys, time
from dragnet.stokes import StokesParams, solve
from dragnet.unitcells import UnitCell
packing, d, pos, resolution, solver, symmetry = json.loads(sys.argv[1])
t0 = time.perf_counter()
res = solve(UnitCell.from_params(packing, d=d, center=tuple(pos)), resolution,
            StokesParams(solver=solver, symmetry=symmetry))
wall = time.perf_counter() - t0
print(json.dumps(dict(packing=packing, d=d, pos=pos, n_cells=res.mesh.n_cells,
    n_dofs=res.n_dofs, solver=res.solver.ksp, iterations=res.solver.iterations,
    mesh_s=res.timings.mesh, assemble_s=res.timings.assemble, solve_s=res.timings.solve,
    forces_s=res.timings.forces, total_s=wall, drag=res.small_drag_normalized,
    balance_error=res.balance_error, mirror=res.mirror_label,
    peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--resolution", default="production")
    ap.add_argument("--solver", default="auto", choices=("auto", "direct", "iterative"))
    ap.add_argument("--symmetry", action="store_true", help="use the cells' mirror planes")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    rows, failed = [], []
    for packing, d, pos in CASES:
        arg = json.dumps([packing, d, pos, args.resolution, args.solver, args.symmetry])
        # (no warm-up run: the forms' JIT cache persists between processes, so only the first
        # run on a fresh cache pays for compilation; run the bench twice there)
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, arg], capture_output=True, text=True, env=env
        )
        if out.returncode:
            print(out.stderr[-2000:], file=sys.stderr)
            failed.append(f"{packing} d={d:.1e}")
            print(f"{packing:4s} d={d:.1e} FAILED (exit {out.returncode})", flush=True)
            continue
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(
            f"{packing:4s} d={d:.1e} {r['n_cells']:7d} cells {r['n_dofs']:8d} dofs "
            f"{r['iterations']:4d} it  mesh {r['mesh_s']:5.1f}  asm {r['assemble_s']:4.1f}  "
            f"solve {r['solve_s']:5.1f}  forces {r['forces_s']:4.1f}  total {r['total_s']:5.1f} s"
            f"  peak {r['peak_mb']:6.0f} MB  balance {r['balance_error']:.2e}  {r['solver']}"
            f"  drag {r['drag']:.6e}  mirror {r['mirror']}",
            flush=True,
        )
    if rows:
        tot = [r["total_s"] for r in rows]
        print(
            f"median {statistics.median(tot):.1f} s per case, max {max(tot):.1f} s; "
            f"peak memory max {max(r['peak_mb'] for r in rows):.0f} MB "
            f"(targets: median <= 10 s, peak <= 2048 MB)"
        )
    if failed:  # a case killed (e.g. out of memory) must not vanish from the targets' line
        print(f"{len(failed)} of {len(CASES)} cases FAILED: {', '.join(failed)}")
    if args.json:
        print(json.dumps(rows, indent=1))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
