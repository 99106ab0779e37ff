"""Would a METIS ordering speed up MUMPS here? Factorisation flops with PORD against METIS.

Debian's MUMPS is built without METIS and SCOTCH: whatever ICNTL(7) asks, it orders with PORD
(``Ordering based on PORD`` in its statistics). PETSc's Cholesky interface ignores an
ordering it is given, its LU interface passes it to MUMPS (ICNTL(7) = 1, PERM_IN). So this
compares, on the assembled Stokes matrix of one cell, MUMPS LU with its own PORD ordering and
MUMPS LU with a METIS nested-dissection ordering (``METIS_NodeND`` of the system's
``libmetis.so.5`` through ctypes, on the symmetrised graph): the flop counts and factor sizes
tell what the ordering is worth to the LDL^T solve too::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/mumps_ordering.py \\
        [--packing BCC --d 1e-4 --pos 0.003 0.005 0.001 --resolution production]

Both factorisations are out of core (the LU factors are twice the LDL^T ones).
"""

from __future__ import annotations

import argparse
import ctypes
import sys
import time

import numpy as np


def metis_nodend(indptr, indices, n):
    """``METIS_NodeND`` of a graph in CSR form (no diagonal): the permutation ``perm``."""
    lib = ctypes.CDLL("libmetis.so.5")
    # METIS_NOPTIONS = 40 values of idx_t, all -1: a 64-bit idx_t fills 320 bytes, a 32-bit 160
    probe = np.zeros(40, dtype=np.int64)
    lib.METIS_SetDefaultOptions(probe.ctypes.data_as(ctypes.c_void_p))
    idx = np.int64 if (probe.view(np.int32)[40:80] == -1).all() else np.int32
    xadj, adj = (np.ascontiguousarray(a, dtype=idx) for a in (indptr, indices))
    nv = np.array([n], dtype=idx)
    opts = np.full(40, -1, dtype=idx)
    lib.METIS_SetDefaultOptions(opts.ctypes.data_as(ctypes.c_void_p))
    perm, iperm = np.empty(n, dtype=idx), np.empty(n, dtype=idx)

    def p(a):
        return a.ctypes.data_as(ctypes.c_void_p)

    rc = lib.METIS_NodeND(p(nv), p(xadj), p(adj), None, p(opts), p(perm), p(iperm))
    if rc != 1:
        raise RuntimeError(f"METIS_NodeND returned {rc}")
    return perm


def assembled_system(cm):
    """The direct solver's matrix and right-hand side of ``cm`` (AIJ), as solve_mesh builds."""
    from petsc4py import PETSc

    from dragnet.stokes import StokesParams, solve_mesh

    got = {}

    class _Stop(Exception):
        pass

    class Capture(PETSc.KSP):  # solve_mesh assembles and solves in one call: stop at the solve
        def solve(self, b, x):
            A = self.getOperators()[0]
            got["A"], got["b"] = A.copy(), b.copy()
            raise _Stop

    real, PETSc.KSP = PETSc.KSP, Capture
    try:
        solve_mesh(cm, StokesParams(solver="direct", symmetric_storage=False))
    except _Stop:
        pass
    finally:
        PETSc.KSP = real
    return got["A"], got["b"]


def lu(A, b, perm=None):
    """MUMPS LU (out of core) of A, in PORD order or in ``perm``: (flops, factor entries, s)."""
    from petsc4py import PETSc

    M = A
    if perm is not None:
        isp = PETSc.IS().createGeneral(perm.astype(PETSc.IntType))
        M = A.permute(isp, isp)
    ksp = PETSc.KSP().create()
    ksp.setOperators(M)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    if perm is not None:
        pc.setFactorOrdering("natural")  # the permuted matrix in its own order: PERM_IN = perm
    pc.setFactorSolverType("mumps")
    pc.setFactorSetUpSolverType()
    F = pc.getFactorMatrix()
    F.setMumpsIcntl(22, 1)
    t = time.perf_counter()
    ksp.setUp()
    seconds = time.perf_counter() - t
    out = (F.getMumpsRinfog(1), F.getMumpsInfog(29), F.getMumpsInfog(7), seconds)
    rhs = b if perm is None else b.copy()
    if perm is not None:
        rhs.permute(isp)
    x = rhs.duplicate()
    ksp.solve(rhs, x)
    r = rhs.duplicate()
    M.mult(x, r)
    r.axpy(-1.0, rhs)
    residual = r.norm() / rhs.norm()
    del F
    pc.reset()
    ksp.destroy()
    if M is not A:
        M.destroy()
    return (*out, residual)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--packing", default="BCC")
    ap.add_argument("--d", type=float, default=1e-4)
    ap.add_argument("--pos", type=float, nargs=3, default=(0.003, 0.005, 0.001))
    ap.add_argument("--resolution", default="production")
    args = ap.parse_args(argv)
    import scipy.sparse as sp

    from dragnet.unitcells import UnitCell, mesh_cell

    cell = UnitCell.from_params(args.packing, d=args.d, center=tuple(args.pos))
    A, b = assembled_system(mesh_cell(cell, args.resolution))
    n = A.getSize()[0]
    ip, ind, val = A.getValuesCSR()
    S = sp.csr_matrix((np.ones_like(val), ind, ip), shape=(n, n))
    G = (S + S.T).tocsr()
    G.setdiag(0)
    G.eliminate_zeros()
    G.sort_indices()
    t = time.perf_counter()
    perm = metis_nodend(G.indptr, G.indices, n)
    t_metis = time.perf_counter() - t
    print(
        f"{args.packing} d={args.d:g} at {tuple(args.pos)} {args.resolution}: {n} unknowns, "
        f"{len(val)} entries; METIS_NodeND {t_metis:.1f} s"
    )
    for name, p in (("PORD (MUMPS's own)", None), ("METIS NodeND", perm)):
        flops, nnz, used, s, res = lu(A, b, p)
        print(
            f"  LU {name:20s} ICNTL(7) used {used}: {flops:.3e} flops, {nnz:.3e} factor "
            f"entries, factorisation {s:.1f} s, residual {res:.1e}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
