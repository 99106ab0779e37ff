"""Iterative Stokes solver against MUMPS: iterations, CPU seconds, peak memory, forces.

Each (case, resolution, solver) runs in its own process (one OpenMP/BLAS thread), so that its
peak resident memory (``ru_maxrss``, meshing included) is its own. CPU seconds are the process
time of assembly + solve (``time.process_time``), robust against a loaded machine, unlike wall
time. ``ddrag`` is the relative difference of the small-sphere drag from MUMPS's on the same
mesh (meshes are deterministic), ``bal`` the variational force balance error.

Solvers: ``direct`` (MUMPS LDL^T), ``iterative`` (the default iterative solver, GMRES + block
upper-triangular preconditioner, see ``dragnet.stokes._solver.ITERATIVE_DEFAULTS``),
``minres`` (the previous default: MINRES + block-diagonal preconditioner, hybrid Gauss-Seidel
BoomerAMG without aggressive coarsening).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_iterative.py \
        [--cases SC,BCC,FCC] [--resolutions production] [--solvers direct,iterative]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys

CASES = {
    "SC": ("SC", 1e-4, (0.005, 0.0075, 0.005)),
    "BCC": ("BCC", 1e-4, (0.003, 0.005, 0.001)),
    "FCC": ("FCC", 1e-4, (0.0025, 0.0025, 0.0025)),
}

_P = "dragnet_iterative_"
_H = _P + "fieldsplit_u_pc_hypre_boomeramg_"
SOLVERS = {
    "direct": ("direct", {}),
    "iterative": ("iterative", {}),
    "minres": (
        "iterative",
        {
            _P + "ksp_type": "minres",
            _P + "ksp_pc_side": "left",
            _P + "pc_fieldsplit_schur_fact_type": "diag",
            _H + "agg_nl": 0,
            _H + "relax_type_all": "symmetric-SOR/Jacobi",
        },
    ),
}

_CHILD = r"""
import json, resource, sys, time
from petsc4py import PETSc
import dragnet.stokes._solver as S
from dragnet.stokes import StokesParams, solve_mesh
from dragnet.unitcells import UnitCell, mesh_cell
packing, d, pos, resolution, solver, opts = json.loads(sys.argv[1])
for k, v in opts.items():
    PETSc.Options()[k] = v
cpu = {}
_orig = S._solve_linear
def timed(*a, **k):
    c = time.process_time()
    out = _orig(*a, **k)
    cpu["asm_solve"] = time.process_time() - c
    return out
S._solve_linear = timed
cm = mesh_cell(UnitCell.from_params(packing, d=d, center=tuple(pos)), resolution)
mesh_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
res = solve_mesh(cm, StokesParams(solver=solver))
print(json.dumps(dict(n_dofs=res.n_dofs, ksp=res.solver.ksp, iterations=res.solver.iterations,
    residual=res.solver.residual, cpu_s=cpu["asm_solve"], wall_asm=res.timings.assemble,
    wall_solve=res.timings.solve, drag=res.small_drag_normalized,
    bal=res.balance_error_variational, mesh_mb=mesh_mb,
    peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""


def run_one(case, resolution, solver):
    packing, d, pos = CASES[case]
    kind, opts = SOLVERS[solver]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    arg = json.dumps([packing, d, pos, resolution, kind, opts])
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, arg], capture_output=True, text=True, env=env
    )
    if out.returncode:
        return dict(case=case, resolution=resolution, solver=solver, error=out.stderr[-800:])
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    return dict(case=case, resolution=resolution, solver=solver, **rec)


def fmt(r, ref):
    if "error" in r:
        return f"{r['case']:4s} {r['resolution']:10s} {r['solver']:9s} FAILED {r['error'][-300:]!r}"
    dd = f"{abs(r['drag'] - ref) / abs(ref):8.1e}" if ref else "       -"
    return (
        f"{r['case']:4s} {r['resolution']:10s} {r['solver']:9s} {r['n_dofs']:8d} "
        f"{r['iterations']:5d} "
        f"{r['cpu_s']:7.1f} {r['peak_mb']:7.0f} {r['mesh_mb']:7.0f} {r['drag']:.10e} {dd} "
        f"{r['bal']:8.1e}"
    )


HEADER = (
    "case resolution solver        dofs   its  cpu[s] peak[MB] mesh[MB] small drag"
    "          ddrag      bal"
)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", default="SC,BCC,FCC")
    ap.add_argument("--resolutions", default="production")
    ap.add_argument("--solvers", default="direct,iterative")
    ap.add_argument("--jsonl", help="append the records to this file")
    args = ap.parse_args(argv)
    with open("/proc/loadavg") as f:
        load = " ".join(f.read().split()[:3])
    print(
        f"# {' '.join(['OMP_NUM_THREADS=1', sys.executable, *sys.argv])}\n"
        f"# {datetime.datetime.now().isoformat(timespec='seconds')}, load average {load} "
        f"(at start; {os.cpu_count()} cores)\n# cpu = process time of assembly + solve; peak = "
        "ru_maxrss of the process (meshing included); mesh = ru_maxrss after meshing"
    )
    print(HEADER, flush=True)
    for case in args.cases.split(","):
        for resolution in args.resolutions.split(","):
            ref = None
            for solver in args.solvers.split(","):
                r = run_one(case, resolution, solver)
                if solver == "direct" and "drag" in r:
                    ref = r["drag"]
                print(fmt(r, ref), flush=True)
                if args.jsonl:
                    with open(args.jsonl, "a") as f:
                        f.write(json.dumps(r) + "\n")
    with open("/proc/loadavg") as f:
        print(f"# load average at the end {' '.join(f.read().split()[:3])}")


if __name__ == "__main__":
    main()
