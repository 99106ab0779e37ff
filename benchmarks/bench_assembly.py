"""Assembly of the direct solver's saddle-point matrix: block against nest + convert.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_assembly.py [--packing SC] [--d 1e-4]
        [--pos 0.005 0.0075 0.005] [--resolution production] [--repeat 3]

Meshes one cell, then assembles the Taylor–Hood Stokes matrix of the ``cell`` mode (with its
Dirichlet conditions, as ``dragnet.stokes`` does) both ways, alternately, ``--repeat`` times:
``assemble_matrix_block`` and ``assemble_matrix_nest`` followed by an in-place
``convert("aij")`` (what the solver does). Prints the best wall time of each (sparsity pattern
and insertion included) and the largest entry difference of the two matrices (0 when they are
the same matrix).
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", default="SC")
    ap.add_argument("--d", type=float, default=1e-4)
    ap.add_argument("--pos", type=float, nargs=3, default=(0.005, 0.0075, 0.005))
    ap.add_argument("--resolution", default="production")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fp
    from petsc4py import PETSc

    from dragnet._compat import scalar_space, vector_space
    from dragnet.unitcells import UnitCell, mesh_cell

    cell = UnitCell.from_params(args.packing, d=args.d, center=tuple(args.pos))
    cm = mesh_cell(cell, args.resolution)
    msh, ft, tags = cm.mesh, cm.facet_tags, cm.tags
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, fdim + 1)
    V, Q = vector_space(msh, 2), scalar_space(msh, 1)
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
    dx4 = ufl.dx(domain=msh, metadata={"quadrature_degree": 4})
    eps = ufl.sym(ufl.grad(u)), ufl.sym(ufl.grad(v))
    a = fem.form(
        [
            [2e-3 * ufl.inner(*eps) * ufl.dx, -p * ufl.div(v) * dx4],
            [-q * ufl.div(u) * dx4, None],
        ]
    )
    walls = [ft.find(t) for t in tags.spheres.values()]
    import numpy as np

    facets = np.unique(np.concatenate(walls)).astype(np.int32)
    zero = np.zeros(3, dtype=PETSc.ScalarType)
    bcs = [fem.dirichletbc(zero, fem.locate_dofs_topological(V, fdim, facets), V)]

    def block():
        A = fp.assemble_matrix_block(a, bcs=bcs)
        A.assemble()
        return A

    def nest():
        A = fp.assemble_matrix_nest(a, bcs=bcs)
        A.assemble()
        A.convert("aij")
        return A

    best = {"block": float("inf"), "nest+convert": float("inf")}
    mats = {}
    for _ in range(args.repeat):
        for name, fn in (("block", block), ("nest+convert", nest)):
            t0 = time.perf_counter()
            A = fn()
            best[name] = min(best[name], time.perf_counter() - t0)
            if name in mats:
                A.destroy()
            else:
                mats[name] = A
    D = mats["block"].copy()
    D.axpy(-1.0, mats["nest+convert"], structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    diff = D.norm(PETSc.NormType.NORM_INFINITY)
    n = mats["block"].getSize()[0]
    print(
        f"{args.packing} d={args.d:.1e} {args.resolution}: {n} unknowns, "
        f"{mats['block'].getInfo()['nz_used']:.0f} nonzeros"
    )
    for name, t in best.items():
        print(f"  {name:13s} {t:6.2f} s  (best of {args.repeat})")
    print(f"  largest row sum of |difference|: {diff:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
