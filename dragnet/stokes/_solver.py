"""Taylor–Hood P2/P1 Stokes flow in a unit cell's pore space and the drag on every sphere.

Boundary conditions (SPEC §2):

``cell`` mode
    Inlet ``y = 0`` and outlet ``y = L``: pressure ``ΔP`` and ``0`` imposed weakly (natural
    condition) together with zero tangential velocity (``u_x = u_z = 0``). For the skeleton,
    inlet and outlet are mirror planes; reflecting the flow about them and reversing it is a
    symmetry of the Stokes problem, so on those planes the tangential velocity vanishes and
    the pressure is uniform: the cell is then an *exact* model of the infinite array (the
    do-nothing condition alone is only close). Since ``u_t = 0`` and ``div u = 0`` give
    ``∂u_n/∂n = 0`` there, the normal traction is exactly ``−p``. Lateral faces: symmetry
    (``u·n = 0``, zero tangential traction). No-slip on every sphere.
``periodic`` mode
    Periodic in x, y and z (dolfinx_mpc, separate velocity and pressure spaces in a nest
    system), driven by a uniform body force ``ΔP/L`` along +y; the pressure is the periodic
    fluctuation, so each sphere also carries ``(ΔP/L)·V_i`` from the mean gradient.

Forces: the variational (residual) form (see :mod:`._conventions`) and the raw surface
integral, each with the cut-sphere correction: a section of a sphere cut by the inlet or
outlet plane is interior to the physical sphere in the infinite array, where the opposite
piece sits at a pressure lower by ΔP (for SC, a contact neck through the face joins a sphere
to its neighbour's image the same way). Each piece gets ``ΔP/2 × (its section area)`` along
+y (mean-pressure convention: independent of the pressure datum, the two sides of a section
add up to ΔP·A), so that the forces of all spheres add up to ΔP·L². Forces on open pieces
(half and eighth spheres) still depend on the pressure datum; physical spheres do not.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from dragnet.unitcells import RESOLUTIONS, CellMesh, CellParams, MeshParams, UnitCell, mesh_cell

from ._conventions import force_from_residual, traction_on_solid
from ._results import SolverInfo, SphereForce, StokesParams, StokesResult, Timings, mirror_label

__all__ = ["solve", "solve_mesh"]

log = logging.getLogger(__name__)


def solve(
    cell: UnitCell,
    resolution: MeshParams | str = "production",
    params: StokesParams | None = None,
    comm=None,
    progress=None,
) -> StokesResult:
    """Mesh ``cell`` and solve Stokes flow in it.

    Parameters
    ----------
    cell : UnitCell or CellParams
        Geometry (with or without small sphere); parameters are validated into a cell.
    resolution : MeshParams or str
        Mesh settings or a name of :data:`dragnet.unitcells.RESOLUTIONS`.
    params : StokesParams, optional
        Physics and solver settings.
    comm : MPI communicator, optional
        Defaults to COMM_WORLD.
    progress : callable, optional
        Called with one line of text when the mesh is built (its size) and when the solve
        is done, on every MPI rank (a command-line tool prints on rank 0 only).

    Returns
    -------
    StokesResult
    """
    params = params or StokesParams()
    if isinstance(cell, CellParams):
        cell = UnitCell(cell)
    if not isinstance(cell, UnitCell):
        raise TypeError(f"cell must be a UnitCell or CellParams, got {type(cell).__name__}")
    if isinstance(resolution, str) and resolution not in RESOLUTIONS:
        raise ValueError(f"resolution={resolution!r} is not one of {sorted(RESOLUTIONS)}")
    t0 = time.perf_counter()
    mirror = cell.mirror_planes() if params.symmetry else (False, False)
    if params.symmetry and not any(mirror):
        log.info("symmetry=True: the cell has no mirror plane (small sphere off x, z = L/2)")
    cm = mesh_cell(cell, resolution, comm=comm, periodic=params.mode == "periodic", mirror=mirror)
    t_mesh = time.perf_counter() - t0
    if progress is not None:
        part = (
            ""
            if not any(mirror)
            else f" (the part the mirror planes leave: {mirror_label(mirror)})"
        )
        progress(
            f"meshed {cm.stats.n_cells:,} cells{part} in {t_mesh:.1f} s; "
            f"assembling and solving ({params.solver} solver) ..."
        )
    res = solve_mesh(cm, params, t_mesh=t_mesh)
    if progress is not None:
        t = res.timings
        progress(
            f"solved {res.n_dofs:,} unknowns ({res.solver.ksp}) in "
            f"{t.assemble + t.solve:.1f} s; forces in {t.forces:.1f} s"
        )
    return res


def solve_mesh(
    cm: CellMesh, params: StokesParams | None = None, t_mesh: float = 0.0, keep_fields=False
) -> StokesResult:
    """Solve on an existing :class:`~dragnet.unitcells.CellMesh`.

    ``keep_fields=True`` keeps the velocity and pressure Functions in ``result.fields``.
    """
    import ufl
    from dolfinx import fem
    from mpi4py import MPI
    from petsc4py import PETSc

    from dragnet._compat import scalar_space, vector_space, versions

    params = params or StokesParams()
    periodic = params.mode == "periodic"
    if periodic and cm.facet_tags is not None and not getattr(cm, "periodic", False):
        raise ValueError("periodic mode needs a mesh built with periodic=True (matching faces)")
    t0 = time.perf_counter()
    msh, ft, tags, cell = cm.mesh, cm.facet_tags, cm.tags, cm.cell
    comm = msh.comm
    L, dp, mu_v = cell.L, params.dp, params.mu
    mirror = tuple(getattr(cm, "mirror", (False, False)))
    if periodic and any(mirror):
        raise ValueError("periodic mode needs the whole cell (a mesh built without mirror planes)")
    # the meshed box [0, ex] × [0, L] × [0, ez]: a cell reduced by its mirror planes
    ext = (L / 2 if mirror[0] else L, L, L / 2 if mirror[1] else L)
    face_area = ext[0] * ext[2]
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, msh.topology.dim)
    V, Q = vector_space(msh, 2), scalar_space(msh, 1)
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
    mu = fem.Constant(msh, PETSc.ScalarType(mu_v))
    n = ufl.FacetNormal(msh)
    ds = ufl.Measure("ds", domain=msh, subdomain_data=ft)
    dx = ufl.dx(domain=msh)

    def eps(w):
        return ufl.sym(ufl.grad(w))

    zero_q = fem.Constant(msh, PETSc.ScalarType(0.0))
    a_uu = 2 * mu * ufl.inner(eps(u), eps(v)) * dx
    # On a degree-2 geometry p·div(v)·det J = p·(∇̂v : cof J) is a polynomial of degree 4:
    # integrate it exactly, so that a uniform pressure is in exact discrete equilibrium
    # (UFL's estimate, 3, left a spurious flow of a few % of a same-size pressure drop).
    qdeg = 4 if msh.geometry.cmap.degree > 1 else 2
    dx_div = ufl.dx(domain=msh, metadata={"quadrature_degree": qdeg})
    a_up = -p * ufl.div(v) * dx_div
    a_pu = -q * ufl.div(u) * dx_div
    if periodic:
        f = fem.Constant(msh, np.array([0.0, dp / L, 0.0], dtype=PETSc.ScalarType))
        L_u = ufl.inner(f, v) * dx
        a_pp = zero_q * p * q * dx  # gives the pressure slave rows a diagonal
    else:
        # solved with the outlet at 0 and the pressure shifted by p_out afterwards: a uniform
        # pressure is an exact discrete equilibrium (the exact quadratures below), and a large
        # datum in the right-hand side would loosen the solver's tolerance and the residual
        # check, both relative to |b|, by p_out / dp
        p_in = fem.Constant(msh, PETSc.ScalarType(dp))
        p_out = fem.Constant(msh, PETSc.ScalarType(0.0))
        # degree 4: exact for p·(v·n) ds on facets with curved (in-plane) edges, matching the
        # exact volume term above
        ds4 = ufl.Measure("ds", domain=msh, subdomain_data=ft, metadata={"quadrature_degree": 4})
        L_u = -p_in * ufl.dot(v, n) * ds4(tags.faces["inlet"]) - p_out * ufl.dot(v, n) * ds4(
            tags.faces["outlet"]
        )
        a_pp = None
    a = [[a_uu, a_up], [a_pu, a_pp]]
    Lf = [L_u, zero_q * q * dx]
    a_form, L_form = fem.form(a), fem.form(Lf)

    # Dirichlet conditions: no-slip on all spheres; in cell mode the mirror-plane components.
    sphere_facets = np.unique(
        np.concatenate([ft.find(t) for t in tags.spheres.values()]).astype(np.int32)
    )
    zero3 = np.zeros(3, dtype=PETSc.ScalarType)
    bcs = [fem.dirichletbc(zero3, fem.locate_dofs_topological(V, fdim, sphere_facets), V)]
    if not periodic:
        comp = {"inlet": (0, 2), "outlet": (0, 2), "x0": (0,), "x1": (0,), "z0": (2,), "z1": (2,)}
        for face, comps in comp.items():
            facets = ft.find(tags.faces[face])
            for c in comps:
                dofs = fem.locate_dofs_topological(V.sub(c), fdim, facets)
                bcs.append(fem.dirichletbc(PETSc.ScalarType(0.0), dofs, V.sub(c)))

    n_dofs = V.dofmap.index_map.size_global * V.dofmap.index_map_bs + Q.dofmap.index_map.size_global
    kind = params.solver
    if kind == "auto":
        kind = "direct" if n_dofs <= params.direct_max_dofs else "iterative"
    mpcs = _periodic_constraints(V, Q, ft, tags, L, bcs) if periodic else None
    uh, ph, info, t_asm, t_solve = _solve_linear(
        a_form, L_form, a, bcs, V, Q, mu, dx, kind, params, mpcs
    )
    if not periodic and params.p_out != 0.0:
        ph.x.array[:] += params.p_out  # the datum (see p_in, p_out above), ghosts included
        p_in.value = dp + params.p_out
        p_out.value = params.p_out
    t1 = time.perf_counter()

    # --- forces -----------------------------------------------------------------------------
    names = list(tags.spheres)
    # residual of the momentum equation, R(v) = a((u_h, p_h), (v, 0)) − ℓ(v)
    R = fem.form(2 * mu * ufl.inner(eps(uh), eps(v)) * dx - ph * ufl.div(v) * dx_div - L_u)
    from dolfinx.fem.petsc import assemble_vector

    r = assemble_vector(R)
    n_own = V.dofmap.index_map.size_local
    try:
        r.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        r_own = r.array_r.reshape(-1, 3)[:n_own].copy()
    finally:
        r.destroy()  # the numpy copy is all that is used below
    # each wall dof belongs to one sphere; dofs on the rim shared by two necks are split
    dofsets = {}
    count = np.zeros(n_own)
    for name in names:
        d = fem.locate_dofs_topological(V, fdim, ft.find(tags.spheres[name]))
        d = d[d < n_own]
        dofsets[name] = d
        count[d] += 1
    r_use = r_own
    if any(mirror):
        # a rim dof where a neck meets a mirror plane is shared, in the whole cell, by the
        # sphere and its partner (half each), and its residual normal to the plane cancels
        # there; here it holds the plane's reaction: keep the tangential part only, so that
        # the reflected forces are the whole cell's
        r_use = r_own.copy()
        for axis, face in ((0, "x1"), (2, "z1")):
            if not mirror[axis // 2]:
                continue
            plane = fem.locate_dofs_topological(V, fdim, ft.find(tags.faces[face]))
            plane = plane[plane < n_own]
            for name in names:
                if cell.mirror_partner(name, axis) != name:
                    r_use[np.intersect1d(dofsets[name], plane), axis] = 0.0
    F_var = {}
    for name in names:
        d = dofsets[name]
        local = (r_use[d] / count[d, None]).sum(axis=0)
        F_var[name] = force_from_residual(comm.allreduce(local, op=MPI.SUM))

    def surf(expr, tag):
        return comm.allreduce(fem.assemble_scalar(fem.form(expr * ds(tag))), op=MPI.SUM)

    t_sol = traction_on_solid(uh, ph, mu, n)
    F_surf = {nm: np.array([surf(t_sol[k], tags.spheres[nm]) for k in range(3)]) for nm in names}
    face_forces = {fc: [surf(t_sol[k], tg) for k in range(3)] for fc, tg in tags.faces.items()}
    flux = surf(ufl.dot(uh, n), tags.faces["outlet"])
    fluid_vol = comm.allreduce(fem.assemble_scalar(fem.form(1.0 * dx)), op=MPI.SUM)

    # cut-sphere correction (cell mode) or mean-gradient force (periodic mode), per sphere
    corr = {nm: 0.0 for nm in names}
    bal_faces = 0.0
    datum = 0.0  # force of a uniform p_out on all spheres: p_out (A_in − A_out), ~0
    if periodic:
        vols = dict(cell.large_volumes)
        if cell.small is not None:
            vols["small"] = cell.small_volume
        solid_mesh = L**3 - fluid_vol  # scale so that the mean-gradient forces sum exactly
        scale = solid_mesh / sum(vols[nm] for nm in names)
        for nm in names:
            corr[nm] = dp / L * vols[nm] * scale
    else:
        # Sections on the inlet/outlet planes join a piece to its continuation across the
        # face, where the pressure is lower (higher) by ΔP: the same sphere (BCC/FCC spheres
        # cut through their centre) or, for a neck through a face (SC), the neighbour it is
        # fused to. Each piece gets ΔP/2 × its section area along +y (mean-pressure
        # convention: datum-free, the two sides of one section add up to ΔP·A, and all forces
        # add up to ΔP·L²).
        # With the outlet at the datum the variational forces add up to ΔP·A_in exactly, so
        # the sum is ΔP·L² up to the difference of the two faces' meshed sections (inlet and
        # outlet approximate the cut circles separately): ``bal_faces`` below.
        fluid_areas = {f: surf(1.0, tags.faces[f]) for f in ("inlet", "outlet")}
        datum = params.p_out * (fluid_areas["inlet"] - fluid_areas["outlet"])
        bal_faces = fluid_areas["inlet"] / face_area - 1.0
        for face in ("inlet", "outlet"):
            cut = cell.cut_areas(face, extent=ext)
            if not cut:
                continue
            fluid_area = fluid_areas[face]
            scale = (face_area - fluid_area) / sum(cut.values())  # the mesh's own cut area
            bal_faces += 0.5 * (face_area - fluid_area) / face_area
            for nm, area in cut.items():
                corr[nm] += 0.5 * dp * area * scale
    fractions = {s.name: s.fraction for s in cell.large}
    fractions["small"] = 1.0
    Fv_all = {nm: F_var[nm] + np.array([0.0, corr[nm], 0.0]) for nm in names}
    Fs_all = {nm: F_surf[nm] + np.array([0.0, corr[nm], 0.0]) for nm in names}
    corr_all = dict(corr)
    if any(mirror):
        # back to the whole cell: a sphere's part beyond a mirror plane is the mirror image of
        # its partner's part inside (F_S = F_in[S] + M F_in[partner(S)], M the reflection)
        order = [s.name for s in cell.large] + (["small"] if cell.small is not None else [])
        for axis, on in ((0, mirror[0]), (2, mirror[1])):
            if not on:
                continue
            M = np.ones(3)
            M[axis] = -1.0
            part = {nm: cell.mirror_partner(nm, axis) for nm in order}

            def reflect(d, zero, m, part=part):
                return {
                    nm: d.get(nm, zero) + m * d.get(part[nm], zero)
                    for nm in order
                    if nm in d or part[nm] in d
                }

            Fv_all, Fs_all = reflect(Fv_all, np.zeros(3), M), reflect(Fs_all, np.zeros(3), M)
            corr_all = reflect(corr_all, 0.0, 1.0)  # a y-force: unchanged by the reflection
            # faces: the one at 0 stays, its mirror is the face at L; the others double
            lo, hi = {0: ("x0", "x1"), 2: ("z0", "z1")}[axis]
            ff = {}
            for fc, F in face_forces.items():
                F = np.asarray(F)
                if fc == lo:
                    ff[lo], ff[hi] = F, M * F
                elif fc != hi:  # the face ``hi`` of the box is the mirror plane: internal
                    ff[fc] = F + M * F
            face_forces = {fc: [float(v) for v in ff[fc]] for fc in face_forces}
            flux, fluid_vol, datum = 2.0 * flux, 2.0 * fluid_vol, 2.0 * datum
        names = list(Fv_all)
    forces = []
    for nm in names:
        Fv, Fs = Fv_all[nm], Fs_all[nm]
        forces.append(
            SphereForce(
                nm,
                tuple(map(float, Fv)),
                tuple(map(float, Fs)),
                float(corr_all[nm]),
                fractions.get(nm, 1.0),
            )
        )
    total = dp * L**2
    # relative to ΔP·L²: undefined without a pressure drop (NaN, as the normalised drags)
    nan = float("nan")
    # datum-free: a uniform pressure adds p_out (A_in − A_out) to the sum, which the meshed
    # sections make nonzero; it is not an error of the solve
    bal_s = abs(sum(f.F_surface[1] for f in forces) - datum - total) / abs(total) if total else nan
    bal_v = abs(sum(f.F[1] for f in forces) - datum - total) / abs(total) if total else nan
    U = flux / L**2
    t_forces = time.perf_counter() - t1
    total_t = time.perf_counter() - t0 + t_mesh
    from dataclasses import asdict

    return StokesResult(
        packing=cell.packing,
        params=params,
        forces=tuple(forces),
        face_forces=face_forces,
        flux=float(flux),
        superficial_velocity=float(U),
        permeability=float(mu_v * U * L / dp) if dp else float("nan"),
        balance_error=float(bal_s),
        balance_error_variational=float(bal_v),
        balance_error_faces=float(abs(bal_faces)),
        porosity=float(fluid_vol / L**3),
        mirror=mirror,
        n_dofs=int(n_dofs),
        mesh=cm.stats,
        mesh_params=asdict(cm.params),
        solver=info,
        timings=Timings(t_mesh, t_asm, t_solve, t_forces, total_t),
        versions=versions(),
        n_ranks=comm.size,
        L=L,
        fields=(uh, ph) if keep_fields else None,
    )


def _periodic_constraints(V, Q, ft, tags, L, bcs):
    """dolfinx_mpc constraints: every upper face (x1, outlet, z1) is a slave of the lower one.

    One relation wraps all coordinates at L to 0, so masters never are slaves (edges and
    corners map straight to the lower corner): no constraint chains. This needs *matching*
    face meshes (gmsh ``setPeriodic``, see :func:`dragnet.unitcells.build`): on non-matching
    faces dolfinx_mpc interpolates each slave from the master facet around its image, and
    (i) near an edge that facet has vertices on the lower edge, which are slaves themselves,
    a chain dolfinx_mpc does not resolve, and (ii) an interpolated trace does not carry the
    same flux as its master, so the constant pressure leaves the null space. Either way the
    Krylov solve stalls and the force balance is lost; hence the check below.
    """
    import dolfinx_mpc
    from dolfinx import mesh as dmesh

    upper = np.concatenate([ft.find(tags.faces[f]) for f in ("x1", "outlet", "z1")])
    upper = np.unique(upper).astype(np.int32)
    mt = dmesh.meshtags(V.mesh, V.mesh.topology.dim - 1, upper, np.full(len(upper), 1, np.int32))
    tol = 1e-7 * L

    def relation(x):
        out = x.copy()
        for k in range(3):
            out[k] = np.where(x[k] > L - tol, x[k] - L, x[k])
        return out

    mpc = dolfinx_mpc.MultiPointConstraint(V)
    mpc.create_periodic_constraint_topological(V, mt, 1, relation, bcs)
    mpc.finalize()
    mpc_q = dolfinx_mpc.MultiPointConstraint(Q)
    mpc_q.create_periodic_constraint_topological(Q, mt, 1, relation, [])
    mpc_q.finalize()
    # matching faces: each slave copies one master (weights of the other nodes of the master
    # cell are round-off, ~1e-12); anything else means non-matching faces
    for name, m in (("velocity", mpc), ("pressure", mpc_q)):
        coeffs, offsets = m.coefficients()
        n_bad = 0
        for s in m.slaves[: m.num_local_slaves]:
            c = np.abs(coeffs[offsets[s] : offsets[s + 1]])
            n_bad += abs(c.max() - 1.0) > 1e-8 or c.sum() - c.max() > 1e-8
        n_bad = V.mesh.comm.allreduce(int(n_bad))
        if n_bad:
            raise RuntimeError(
                f"{n_bad} periodic {name} slave dofs are not copies of one master dof: the "
                "face meshes do not match (build the mesh with periodic=True)"
            )
    return mpc, mpc_q


def _mpc_matrix_nest(a, mpcs, bcs):
    """Assemble a nest matrix with dolfinx_mpc, tolerating entries outside its sparsity pattern.

    dolfinx_mpc < 0.10.1 (fixed upstream by jorgensd/dolfinx_mpc#216) builds an incomplete
    sparsity pattern for a rectangular block whose row *and* column spaces both carry a
    constraint (here the velocity-pressure blocks, periodic velocity and periodic pressure).
    Its assembler ignores PETSc's error codes, so every element insertion that meets a missing
    entry is silently cut short: the coupling blocks come out wrong (``A01 != A10^T`` by 10-20 %),
    the constant pressure is no longer a null vector, MINRES cannot converge and GMRES finds a
    wrong solution. Letting PETSc allocate the missing entries gives the exact ``K^T A K``.
    """
    import dolfinx_mpc
    from petsc4py import PETSc

    A = dolfinx_mpc.create_matrix_nest(a, mpcs)
    for i, row in enumerate(a):
        for j, form in enumerate(row):
            if form is not None:
                A.getNestSubMatrix(i, j).setOption(
                    PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False
                )
    dolfinx_mpc.assemble_matrix_nest(A, a, mpcs, bcs)
    A.assemble()
    return A


#: PETSc options prefix of the iterative solver (its defaults below can be overridden with it)
ITERATIVE_PREFIX = "dragnet_iterative_"

#: Defaults of the iterative solver (``benchmarks/bench_iterative.py``): right-preconditioned
#: GMRES with the block upper-triangular preconditioner [[A, Bᵀ], [0, -Mp/μ]]. MINRES with the
#: block-diagonal one needs ~1.5x the iterations on these cells, because the pressure mass matrix
#: is only a fair approximation of the Schur complement here (exact blocks still take ~90
#: iterations: narrow gaps near contacts); the triangular form recovers part of that. The
#: viscous block gets one BoomerAMG V-cycle: nodal coarsening, one level of aggressive
#: coarsening (cheaper cycles, same iterations) and Chebyshev smoothing (cheaper than hybrid
#: Gauss-Seidel per iteration). The old MINRES + block-diagonal solver is the options
#: ``ksp_type minres``, ``ksp_pc_side left`` and ``pc_fieldsplit_schur_fact_type diag`` under
#: the prefix (the Schur "diag" scale -1 turns -Mp/μ into the SPD Mp/μ MINRES needs).
ITERATIVE_DEFAULTS = {
    "ksp_type": "gmres",
    "ksp_pc_side": "right",
    # 50 Krylov vectors, not 150: on a 573k-unknown SC cell 249 iterations instead of 218 in
    # the same time, and 0.44 GB less (1.71 GB peak; bench_stokes_iterative_sc.txt)
    "ksp_gmres_restart": 50,
    "pc_type": "fieldsplit",
    "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "upper",
    "pc_fieldsplit_schur_precondition": "a11",
    "fieldsplit_u_ksp_type": "preonly",
    "fieldsplit_u_pc_type": "hypre",
    "fieldsplit_u_pc_hypre_type": "boomeramg",
    "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5,
    "fieldsplit_u_pc_hypre_boomeramg_coarsen_type": "HMIS",
    "fieldsplit_u_pc_hypre_boomeramg_interp_type": "ext+i",
    "fieldsplit_u_pc_hypre_boomeramg_nodal_coarsen": 4,
    "fieldsplit_u_pc_hypre_boomeramg_vec_interp_variant": 2,
    "fieldsplit_u_pc_hypre_boomeramg_agg_nl": 1,
    "fieldsplit_u_pc_hypre_boomeramg_relax_type_all": "Chebyshev",
    "fieldsplit_p_ksp_type": "preonly",
    "fieldsplit_p_pc_type": "jacobi",
}


def _ksp_iterative(comm, A, P, params):
    """Krylov solver of the nest system ``A`` with the block preconditioner matrix ``P``.

    ``P = [[A_uu, 0], [0, -Mp/μ]]``. Options under :data:`ITERATIVE_PREFIX` override
    :data:`ITERATIVE_DEFAULTS`; ``params.rtol`` and ``params.max_it`` set the tolerances.
    """
    from petsc4py import PETSc

    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A, P)
    ksp.setOptionsPrefix(ITERATIVE_PREFIX)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    isets = P.getNestISs()
    pc.setFieldSplitIS(("u", isets[0][0]), ("p", isets[0][1]))
    opts = PETSc.Options()
    added = []
    for key, val in ITERATIVE_DEFAULTS.items():
        if not opts.hasName(ITERATIVE_PREFIX + key):
            opts[ITERATIVE_PREFIX + key] = val
            added.append(ITERATIVE_PREFIX + key)
    try:
        ksp.setFromOptions()
        ksp.setTolerances(rtol=params.rtol, atol=1e-50, max_it=params.max_it)
        pc.setUp()  # sets up the sub-solvers while the defaults are in the database
    finally:
        for key in added:
            opts.delValue(key)
    return ksp


def _describe_direct(pc, ooc: bool) -> str:
    """``preonly+ldlt(mumps[,ooc][,blr TOL])`` of a finished direct solve.

    Block low-rank factors (``-dragnet_direct_mat_mumps_icntl_35 1|2|3``, tolerance
    ``cntl_7``) are faster and approximate: the description says so (its residual shows it).
    Options that replaced MUMPS, or a factor that cannot be queried, give the plain form.
    """
    from petsc4py import PETSc

    parts = ["mumps", "ooc"] if ooc else ["mumps"]
    try:
        if pc.getFactorSolverType() != "mumps":
            return f"preonly+{pc.getType()}({pc.getFactorSolverType()})"
        F = pc.getFactorMatrix()
        try:
            if F.getMumpsIcntl(35) in (1, 2, 3):
                parts.append(f"blr {F.getMumpsCntl(7):.0e}")
        finally:
            del F  # a live reference would keep the factors (and files) after reset()
    except PETSc.Error:
        pass
    return f"preonly+ldlt({','.join(parts)})"


def _describe(ksp):
    """Short description of the iterative solver, e.g. ``gmres+fieldsplit(schur-upper)``."""
    pc = ksp.getPC()
    desc = f"{ksp.getType()}+{pc.getType()}"
    if pc.getType() == "fieldsplit":
        from petsc4py import PETSc

        opts = PETSc.Options(ksp.getOptionsPrefix())
        kind = opts.getString("pc_fieldsplit_type", ITERATIVE_DEFAULTS["pc_fieldsplit_type"])
        if kind == "schur":
            fact = opts.getString(
                "pc_fieldsplit_schur_fact_type", ITERATIVE_DEFAULTS["pc_fieldsplit_schur_fact_type"]
            )
            kind = f"schur-{fact}"
        sub = "|".join(k.getPC().getType() for k in pc.getFieldSplitSubKSP())
        desc += f"({kind}: {sub}, Mp/mu)"
    return desc


#: File-name prefix of MUMPS's out-of-core factor files (followed by the process id).
_OOC_PREFIX = "dragnet-mumps-"
#: Out-of-core files of a process not running here are removed once this old [s]: a process
#: of another PID namespace (a container sharing the host name and /tmp) may still use its
#: files, but only for the seconds between its factorisation and its solve.
_OOC_STALE_AGE = 900.0
#: A solution whose true relative residual exceeds this (or 100 × rtol) is refused.
_RESIDUAL_LIMIT = 1e-6


def _ooc_host() -> str:
    """The host name as it appears in our out-of-core file names (letters and digits)."""
    import socket

    return "".join(c for c in socket.gethostname() if c.isalnum()) or "host"


def _mumps_out_of_core_env() -> None:
    """Point MUMPS's out-of-core files at the temporary directory, named by host and process.

    MUMPS deletes its files when the factorisation is destroyed; a process killed meanwhile
    leaves them behind, so files of this host's processes that no longer run are removed once
    they are 15 minutes old
    (the host in the name keeps a shared scratch directory safe: another node's files are
    never touched). ``MUMPS_OOC_TMPDIR`` and a ``MUMPS_OOC_PREFIX`` of the user's are respected.
    """
    import os
    import tempfile
    from pathlib import Path

    tmp = os.environ.setdefault("MUMPS_OOC_TMPDIR", tempfile.gettempdir())
    mine = f"{_OOC_PREFIX}{_ooc_host()}-"
    # ours (unset, or inherited from a parent process): named after this host and process
    if os.environ.get("MUMPS_OOC_PREFIX", _OOC_PREFIX).startswith(_OOC_PREFIX):
        os.environ["MUMPS_OOC_PREFIX"] = f"{mine}{os.getpid()}-"
    for f in Path(tmp).glob(f"{mine}*"):
        pid = f.name[len(mine) :].split("-", 1)[0]
        if pid.isdigit() and Path("/proc/self").exists() and not Path(f"/proc/{pid}").exists():
            try:
                if time.time() - f.stat().st_mtime < _OOC_STALE_AGE:
                    continue
                f.unlink()
                log.info("removed stale MUMPS out-of-core file %s", f)
            except OSError:  # another process's, or already gone
                pass


def _solve_linear(a_form, L_form, a_ufl, bcs, V, Q, mu, dx, kind, params, mpcs):
    """Assemble and solve; returns (u_h, p_h, SolverInfo, t_assemble, t_solve)."""
    import ufl
    from dolfinx import fem
    from dolfinx.fem import petsc as fp
    from petsc4py import PETSc

    from dragnet._compat import petsc_vec

    comm = V.mesh.comm
    t0 = time.perf_counter()
    p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
    # preconditioner matrix of the iterative solver: viscous block and -Mp/μ, the negative
    # definite approximation of the Schur complement -B A⁻¹ Bᵀ (see ITERATIVE_DEFAULTS)
    a_p = None
    if kind != "direct" or mpcs is not None:
        a_p = fem.form([[a_ufl[0][0], None], [None, (-1.0 / mu) * p * q * dx]])
    bcs_L = fem.bcs_by_block(fem.extract_function_spaces(L_form), bcs)
    P = None
    if mpcs is None:
        A = fp.assemble_matrix_nest(a_form, bcs=bcs)
        A.assemble()
        if kind == "direct":
            # converted in place (petsc4py's convert without ``out``; the blocks are freed):
            # the same matrix as assemble_matrix_block, entry for entry and with its row
            # layout on every rank, in 65–72 % of the time (benchmarks/bench_assembly.py;
            # assemble_matrix_block inserts through local submatrices)
            A.convert("aij")
            b = fp.assemble_vector_block(L_form, a_form, bcs=bcs)
            if params.symmetric_storage:
                # the upper triangle only (SBAIJ, converted in place): MUMPS's LDL^T then
                # reads its values without a copy (serial), 16 % less peak memory, same factors
                A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
                A.convert("sbaij")
        else:
            # P = [[A_uu, 0], [0, -Mp/μ]] shares A's viscous block (the same form and
            # conditions): assembling it again held a second copy of the largest block
            Mp = fp.assemble_matrix(a_p[1][1], bcs=bcs)
            Mp.assemble()
            P = PETSc.Mat().createNest([[A.getNestSubMatrix(0, 0), None], [None, Mp]], comm=comm)
            P.assemble()
            Mp.destroy()  # the nest holds its own reference
            b = fp.assemble_vector_nest(L_form)
            fp.apply_lifting_nest(b, a_form, bcs=bcs)
            for bs in b.getNestSubVecs():
                bs.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            fp.set_bc_nest(b, bcs_L)
        nsp = null = None
    else:
        import dolfinx_mpc

        mpc, mpc_q = mpcs
        A = _mpc_matrix_nest(a_form, [mpc, mpc_q], bcs)
        P = _mpc_matrix_nest(a_p, [mpc, mpc_q], bcs)
        b = dolfinx_mpc.create_vector_nest(L_form, [mpc, mpc_q])
        dolfinx_mpc.assemble_vector_nest(b, L_form, [mpc, mpc_q])
        bcs1 = fem.bcs_by_block(fem.extract_function_spaces(a_form, 1), bcs)
        for i, bsub in enumerate(b.getNestSubVecs()):
            cols = [j for j in range(2) if a_form[i][j] is not None]
            dolfinx_mpc.apply_lifting(
                bsub, [a_form[i][j] for j in cols], [bcs1[j] for j in cols], [mpc, mpc_q][i]
            )
            bsub.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fp.set_bc_nest(b, bcs_L)
        null = b.duplicate()
        nu_, np_ = null.getNestSubVecs()
        nu_.set(0.0)
        with np_.localForm() as loc:
            loc.set(1.0)
            loc.array[mpc_q.slaves] = 0.0
        null.normalize()
        nsp = PETSc.NullSpace().create(vectors=[null])
        A.setNullSpace(nsp)
        nsp.remove(b)
        if kind == "direct":
            kind = "iterative"  # MUMPS on a nest with a null space is not worth the memory
            if params.solver == "direct":
                log.warning("periodic mode: solver='direct' runs the iterative solver")
    t_asm = time.perf_counter() - t0

    t0 = time.perf_counter()
    ksp = res = None
    x = b.duplicate()

    def free():
        # free the PETSc objects now: left to the garbage collector, the MUMPS factors and
        # matrices of a sweep worker pile up (~1 GB per production case)
        if ksp is not None:
            ksp.getPC().reset()  # the factors (the PC wrapper alone does not release them)
        for obj in (ksp, A, P, b, x, res, nsp, null):
            if obj is not None:
                obj.destroy()

    try:
        if kind == "direct":
            ksp = PETSc.KSP().create(comm)
            ksp.setOperators(A)
            ksp.setType("preonly")
            pc = ksp.getPC()
            # the block system is symmetric (BCs are applied symmetrically by lifting), so
            # MUMPS can factor it as LDL^T (sym=2); options prefix dragnet_direct_ for tuning
            A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            ksp.setOptionsPrefix("dragnet_direct_")
            pc.setType("cholesky")
            pc.setFactorSolverType("mumps")
            ooc = A.getSize()[0] > params.out_of_core_dofs
            if ooc:  # factors on disk: they are most of a direct solve's memory
                _mumps_out_of_core_env()
                pc.setFactorSetUpSolverType()
                F = pc.getFactorMatrix()
                # a factor made here has no prefix (one made in the solve takes the PC's):
                # without it the user's -dragnet_direct_mat_mumps_* options would not reach
                # MUMPS
                F.setOptionsPrefix(ksp.getOptionsPrefix())
                F.setMumpsIcntl(22, 1)
                del F  # a live reference would keep the factors (and files) after reset()
            ksp.setFromOptions()
            ksp.solve(b, x)
            its, desc = 1, _describe_direct(pc, ooc)
        else:
            ksp = _ksp_iterative(comm, A, P, params)
            ksp.solve(b, x)
            its, desc = ksp.getIterationNumber(), _describe(ksp)
        reason = ksp.getConvergedReason()
        res = b.duplicate()
        A.mult(x, res)
        res.axpy(-1.0, b)
        if nsp is not None:
            nsp.remove(res)
        bnorm = b.norm()
        rel = res.norm() / bnorm if bnorm > 0 else res.norm()
    except BaseException:
        free()
        raise
    t_solve = time.perf_counter() - t0

    if reason < 0:
        free()
        raise RuntimeError(
            f"{desc} did not converge (reason {reason}, relative residual {rel:.3e})"
        )
    # the true residual, whatever the solver said: a poor factorisation or a stopping test
    # met too early must not pass as a solution (direct: ~1e-14; iterative: ~rtol)
    limit = max(_RESIDUAL_LIMIT, 100.0 * params.rtol) if kind != "direct" else _RESIDUAL_LIMIT
    if not rel <= limit:
        free()
        raise RuntimeError(
            f"{desc}: relative residual {rel:.3e} of the solution exceeds {limit:.1e} "
            f"(reason {reason}); the forces would not be trustworthy"
        )

    uh = fem.Function(mpcs[0].function_space if mpcs else V)
    ph = fem.Function(mpcs[1].function_space if mpcs else Q)
    nu = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    npl = Q.dofmap.index_map.size_local
    if kind == "direct" and mpcs is None:
        arr = x.array_r
        uh.x.array[:nu] = arr[:nu]
        ph.x.array[:npl] = arr[nu : nu + npl]
    else:
        xu, xp = x.getNestSubVecs()
        uh.x.array[:nu] = xu.array_r[:nu]
        ph.x.array[:npl] = xp.array_r[:npl]
    uh.x.scatter_forward()
    ph.x.scatter_forward()
    if mpcs:
        mpcs[0].backsubstitution(petsc_vec(uh))
        mpcs[1].backsubstitution(petsc_vec(ph))
        uh.x.scatter_forward()
        ph.x.scatter_forward()
    info = SolverInfo(kind, desc, int(its), float(rel), int(reason))
    free()
    return uh, ph, info, t_asm, t_solve
