"""Peak memory and time of one direct (MUMPS LDL^T) solve, with the matrix as SBAIJ or AIJ.

Meshes one cell at a resolution, solves it once and prints the timings, ``ru_maxrss`` and the
resident set sampled every 50 ms through the run (one line per second), so that the meshing,
the assembly and the factorisation can be told apart::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/mumps_memory.py [--full-matrix] \\
        [--packing SC --d 1e-4 --pos 0.005 0.0075 0.005 --resolution production] [--trace]

Extra PETSc options for MUMPS go through ``PETSC_OPTIONS`` with the prefix
``-dragnet_direct_mat_mumps_`` (e.g. ``-dragnet_direct_mat_mumps_icntl_4 2`` for its statistics).
"""

from __future__ import annotations

import argparse
import resource
import sys
import threading
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--packing", default="SC")
    ap.add_argument("--d", type=float, default=1e-4)
    ap.add_argument("--pos", type=float, nargs=3, default=(0.005, 0.0075, 0.005))
    ap.add_argument("--resolution", default="production")
    ap.add_argument("--full-matrix", action="store_true", help="AIJ (symmetric_storage=False)")
    ap.add_argument("--trace", action="store_true", help="print the resident set per second")
    args = ap.parse_args(argv)

    from dragnet.stokes import StokesParams, solve_mesh
    from dragnet.unitcells import UnitCell, mesh_cell

    stage, trace = ["start"], []

    def monitor():
        while True:
            with open("/proc/self/statm") as f:
                rss = int(f.read().split()[1]) * 4096 // 2**20
            trace.append((time.perf_counter(), stage[0], rss))
            time.sleep(0.05)

    threading.Thread(target=monitor, daemon=True).start()
    cell = UnitCell.from_params(args.packing, d=args.d, center=tuple(args.pos))
    stage[0] = "mesh"
    cm = mesh_cell(cell, args.resolution)
    mesh_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
    stage[0] = "solve"
    params = StokesParams(solver="direct", symmetric_storage=not args.full_matrix)
    res = solve_mesh(cm, params)
    stage[0] = "done"
    time.sleep(0.2)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
    t = res.timings
    print(
        f"{args.packing} d={args.d:g} {args.resolution}: {res.n_dofs} unknowns, "
        f"{'AIJ' if args.full_matrix else 'SBAIJ'}, {res.solver.ksp}; assemble {t.assemble:.1f} s,"
        f" solve {t.solve:.1f} s; peak after meshing {mesh_peak} MB, total peak {peak} MB; "
        f"drag {res.small_drag_normalized!r}, residual {res.solver.residual:.1e}"
    )
    if args.trace:
        last = -1
        for tt, s, r in trace:
            if int(tt) != last:
                print(f"  {tt - trace[0][0]:7.1f} s  {s:6s} {r:6d} MB")
                last = int(tt)
    return 0


if __name__ == "__main__":
    sys.exit(main())
