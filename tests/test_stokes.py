"""Physics checks of the Stokes solver (SPEC §2)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from dragnet.stokes import (
    ConvergenceLevel,
    StokesParams,
    analyse_levels,
    richardson,
    solve,
    solve_mesh,
)
from dragnet.unitcells import MeshParams, UnitCell, mesh_cell

L = 0.01
COARSE = MeshParams(scale=1.6)
CASES = {
    "SC": dict(d=1e-3, center=(0.005, 0.005, 0.005)),
    "BCC": dict(d=1e-3, center=(0.005, 0.001, 0.001)),
    "FCC": dict(d=5e-4, center=(0.005, 0.005, 0.005)),
}


def hasimoto_K(c):
    """Hasimoto (1959) / Sangani & Acrivos (1982) dimensionless drag, SC array (SPEC §2)."""
    chi = c ** (1 / 3)
    return 1 / (1 - 1.7601 * chi + chi**3 - 1.5593 * chi**6 + 3.9799 * chi**8 - 3.0734 * chi**10)


@pytest.fixture(scope="module")
def coarse_results():
    out = {}
    for p, kw in CASES.items():
        cell = UnitCell.from_params(p, **kw)
        cm = mesh_cell(cell, COARSE)
        out[p] = (cm, solve_mesh(cm, StokesParams(solver="direct")))
    return out


@pytest.mark.fem
def test_hasimoto_sangani_acrivos_cell_mode():
    c = 0.1
    a = (c * 3 / (32 * math.pi)) ** (1 / 3) * L  # 8 spheres of radius a in the cell
    cell = UnitCell.from_params("SC", skeleton_radius=a)
    res = solve(cell, MeshParams(scale=0.8), StokesParams(solver="direct"))
    K = (res.params.dp * L**2 / 8) / (6 * math.pi * res.params.mu * a * res.superficial_velocity)
    assert K == pytest.approx(hasimoto_K(c), rel=0.01)
    # every sphere carries an eighth of ΔP·L² in the symmetric array
    for f in res.forces:
        assert f.F[1] == pytest.approx(res.total_force / 8, rel=2e-3)
    # the array's permeability from Hasimoto's drag: N·6πμaU·K = ΔP/L with N = 3c/(4πa³)
    assert res.permeability == pytest.approx(2 * a**2 / (9 * c * hasimoto_K(c)), rel=0.01)


@pytest.mark.fem
def test_hasimoto_sangani_acrivos_on_a_quarter_of_the_cell():
    # the skeleton is symmetric in x = L/2 and z = L/2: a quarter of the cell, the same drag
    c = 0.1
    a = (c * 3 / (32 * math.pi)) ** (1 / 3) * L
    cell = UnitCell.from_params("SC", skeleton_radius=a)
    assert cell.mirror_planes() == (True, True)
    res = solve(cell, MeshParams(scale=0.8), StokesParams(solver="direct", symmetry=True))
    assert res.mirror == (True, True)
    K = (res.params.dp * L**2 / 8) / (6 * math.pi * res.params.mu * a * res.superficial_velocity)
    assert K == pytest.approx(hasimoto_K(c), rel=0.01)
    # all 8 spheres come back (2 meshed, 6 by reflection), each with an eighth of ΔP·L²
    assert sorted(f.name for f in res.forces) == sorted(s.name for s in cell.large)
    for f in res.forces:
        assert f.F[1] == pytest.approx(res.total_force / 8, rel=2e-3)
    assert res.balance_error_variational < 1e-12


@pytest.mark.fem
@pytest.mark.parametrize("packing", list(CASES))
def test_mirror_planes_halve_the_cell_and_give_its_forces(coarse_results, packing):
    cm, full = coarse_results[packing]
    cell = cm.cell
    res = solve(cell, COARSE, StokesParams(solver="direct", symmetry=True))
    mirror = cell.mirror_planes()
    assert res.mirror == mirror and any(mirror)
    assert res.n_dofs < 0.6 * full.n_dofs  # half (or a quarter) of the unknowns
    # the whole cell's spheres, in the same order; the balance as exact as on the whole cell
    assert [f.name for f in res.forces] == [f.name for f in full.forces]
    assert res.balance_error_variational < 1e-6  # what the meshed sections leave, as whole
    assert res.balance_error_variational == pytest.approx(res.balance_error_faces, abs=1e-12)
    # the same problem on another mesh: equal to the mesh error of this coarse setting
    assert res.small_drag == pytest.approx(full.small_drag, rel=0.03)
    assert res.permeability == pytest.approx(full.permeability, rel=0.04)
    assert res.porosity == pytest.approx(full.porosity, rel=2e-3)
    # every piece, in all three components (those beyond a plane come from reflection)
    for fa, fb in zip(full.forces, res.forces, strict=True):  # within 0.2 % of ΔP·L²
        np.testing.assert_allclose(fb.F, fa.F, rtol=0.03, atol=2e-3 * full.total_force)
    for fc in full.face_forces:
        np.testing.assert_allclose(
            res.face_forces[fc], full.face_forces[fc], rtol=0.03, atol=2e-3 * full.total_force
        )
    # an outlet pressure adds p_out × the open sections of the pieces (necks through faces):
    # the same on the reduced cell as on the whole (rim dofs on a plane keep only their
    # tangential residual; the plane's reaction would add a p_out term of its own)
    p0 = 1e5
    hi = solve(cell, COARSE, StokesParams(solver="direct", symmetry=True, p_out=p0))
    hi_full = solve_mesh(cm, StokesParams(solver="direct", p_out=p0))
    for a0, a1, b0, b1 in zip(full.forces, hi_full.forces, res.forces, hi.forces, strict=True):
        da, db = np.subtract(a1.F, a0.F), np.subtract(b1.F, b0.F)
        # (the meshed sections differ by a few %, closed pieces by ~1e-5 p_out L²)
        np.testing.assert_allclose(db, da, rtol=0.15, atol=1e-4 * p0 * L**2)
    assert hi.balance_error_variational == pytest.approx(res.balance_error_variational, abs=1e-8)


@pytest.mark.fem
def test_the_z_plane_alone():
    # BCC, small sphere on z = L/2 only: half the cell in z, against the whole cell
    cell = UnitCell.from_params("BCC", d=1e-3, center=(0.001, 0.001, 0.005))
    assert cell.mirror_planes() == (False, True)
    full = solve(cell, COARSE, StokesParams(solver="direct"))
    res = solve(cell, COARSE, StokesParams(solver="direct", symmetry=True))
    assert res.mirror == (False, True) and res.n_dofs < 0.6 * full.n_dofs
    assert [f.name for f in res.forces] == [f.name for f in full.forces]
    assert res.balance_error_variational == pytest.approx(res.balance_error_faces, abs=1e-12)
    F, F0 = np.array(res.force("small").F), np.array(full.force("small").F)
    assert F[2] == 0.0 and F[1] == pytest.approx(F0[1], rel=0.03)
    assert F[0] == pytest.approx(F0[0], rel=0.05)  # the transverse force off the x plane
    assert res.permeability == pytest.approx(full.permeability, rel=0.04)
    # the pieces beyond the plane (reflected) and the faces against the whole cell's
    for fa, fb in zip(full.forces, res.forces, strict=True):
        np.testing.assert_allclose(fb.F, fa.F, rtol=0.03, atol=2e-3 * full.total_force)
    for fc in full.face_forces:
        np.testing.assert_allclose(
            res.face_forces[fc], full.face_forces[fc], rtol=0.03, atol=2e-3 * full.total_force
        )


def test_mirror_planes_need_a_symmetric_cell():
    from dragnet.unitcells import mesh_cell as mc

    cell = UnitCell.from_params("SC", d=1e-3, center=(0.005, 0.005, 0.004))
    assert cell.mirror_planes() == (True, False)
    with pytest.raises(ValueError, match="not symmetric in the plane z = L/2"):
        mc(cell, COARSE, mirror=(True, True))
    with pytest.raises(ValueError, match="mirror planes and periodic faces exclude"):
        mc(cell, COARSE, mirror=(True, False), periodic=True)
    with pytest.raises(ValueError, match="symmetry=True needs mode='cell'"):
        StokesParams(mode="periodic", symmetry=True)
    off = UnitCell.from_params("FCC", d=4e-4, center=(0.0025, 0.0025, 0.0025))
    assert off.mirror_planes() == (False, False)
    # the sections inside half and quarter boxes add up to the whole face's
    for pk in ("SC", "BCC", "FCC"):
        sk = UnitCell.from_params(pk)
        for face in ("inlet", "outlet"):
            whole = sum(sk.cut_areas(face).values())
            half = sum(sk.cut_areas(face, extent=(L / 2, L, L)).values())
            quarter = sum(sk.cut_areas(face, extent=(L / 2, L, L / 2)).values())
            assert 2 * half == pytest.approx(whole, rel=1e-12)
            assert 4 * quarter == pytest.approx(whole, rel=1e-12)


@pytest.mark.fem
@pytest.mark.parametrize("packing", list(CASES))
def test_variational_forces_balance_to_solver_tolerance(coarse_results, packing):
    _, res = coarse_results[packing]
    assert res.balance_error_variational < 1e-7  # exact up to solver and quadrature
    assert res.solver.residual < 1e-10
    # what is left is the mismatch of the meshed inlet and outlet sections, to round-off
    assert res.balance_error_variational == pytest.approx(res.balance_error_faces, abs=1e-12)
    # the surface integral is a diagnostic: a few % on this coarse mesh
    assert res.balance_error < 0.05


@pytest.mark.fem
@pytest.mark.slow
@pytest.mark.parametrize("packing", ["SC", "BCC", "FCC"])
def test_surface_integral_balances_within_half_a_percent_at_production(packing):
    # the raw surface integral of the traction over all spheres of a skeleton cell (touching
    # spheres, no small sphere) against ΔP·L²: at ``production-v2`` SC and BCC miss 0.5 %
    # (1.09 %, 0.73 %; the error is the large spheres' wall gradient), ``production``
    # refines their surface mesh (SC 0.39 %, BCC 0.32 %, FCC 0.23 % here)
    res = solve(UnitCell.from_params(packing), "production", StokesParams(solver="direct"))
    assert res.balance_error <= 0.005
    assert res.balance_error_variational < 1e-7


@pytest.mark.fem
@pytest.mark.parametrize("packing", ["SC", "BCC"])
def test_forces_linear_in_pressure_drop(coarse_results, packing):
    cm, ref = coarse_results[packing]
    res = solve_mesh(cm, StokesParams(solver="direct", dp=3.0))
    for f0, f1 in zip(ref.forces, res.forces, strict=True):
        np.testing.assert_allclose(f1.F, 3 * np.array(f0.F), rtol=1e-8, atol=1e-14)
    assert res.flux == pytest.approx(3 * ref.flux, rel=1e-9)


@pytest.mark.fem
def test_outlet_pressure_moves_neither_whole_spheres_nor_the_balance(coarse_results):
    # FCC: spheres cut by the inlet and outlet planes (open pieces) and by the lateral faces
    cm, ref = coarse_results["FCC"]
    res = solve_mesh(cm, StokesParams(solver="direct", p_out=1e5))
    small, small0 = res.force("small").F, ref.force("small").F
    np.testing.assert_allclose(small, small0, rtol=1e-7, atol=1e-7 * abs(small0[1]))
    assert res.flux == pytest.approx(ref.flux, rel=1e-7)
    # datum-free balances (p_out (A_in − A_out) on the meshed sections is not an error; the
    # sections of this mesh agree, the Table 5.1 data has cases where they differ by 4e-5 L²)
    assert res.balance_error_variational == pytest.approx(ref.balance_error_variational, abs=1e-8)
    assert res.balance_error == pytest.approx(ref.balance_error, abs=1e-8)


@pytest.mark.fem
def test_the_cut_correction_splits_each_section_between_its_sides():
    # SC skeleton, touching: its eight spheres are alike (lattice symmetry), fused through
    # the inlet and outlet by necks and to each other at y = L/2. ΔP/2 × each neck section
    # gives all eight ΔP·L²/8, whatever the outlet pressure; closing a section with its own
    # face's pressure would split them by (ΔP + 2 p_out) × the neck section (3.5 %).
    cm = mesh_cell(UnitCell.from_params("SC", d=None), COARSE)
    res = solve_mesh(cm, StokesParams(solver="direct"))
    hi = solve_mesh(cm, StokesParams(solver="direct", p_out=10 * res.params.dp))
    for r in (res, hi):
        for f in r.forces:
            assert f.F[1] == pytest.approx(r.total_force / 8, rel=5e-3), (f.name, r.params)
    # BCC without contacts: the corner eighths at the inlet and their mirror images in
    # y = L/2 at the outlet differ by ΔP × their section (each gets half of its ΔP·A)
    touching = math.sqrt(3) / 4 * L
    cell = UnitCell.from_params("BCC", d=None, skeleton_radius=0.9 * touching)
    assert not cell.necks
    res = solve(cell, COARSE, StokesParams(solver="direct"))
    cut = cell.cut_areas("inlet")
    assert len(cut) == 4
    for name, area in cut.items():
        f, g = res.force(name), res.force(_y_mirror(name))
        half = pytest.approx(res.params.dp * area / 2, rel=1e-3)  # (scaled to the mesh's)
        assert f.cut_correction == half and g.cut_correction == half
        diff = abs(g.F[1] - f.F[1])
        assert diff == pytest.approx(res.params.dp * area, rel=0.03), (name, diff)


def _y_mirror(name):
    """The piece opposite ``name`` across y = L/2 (lattice-site names carry x, y, z digits)."""
    head, _, digits = name.rpartition("_")
    if len(digits) == 3 and set(digits) <= {"0", "1"}:
        return f"{head}_{digits[0]}{1 - int(digits[1])}{digits[2]}"
    if digits in ("y0", "y1"):
        return f"{head}_y{1 - int(digits[1])}"
    return name


@pytest.mark.fem
@pytest.mark.parametrize("packing", ["SC", "BCC", "FCC"])
def test_uniform_pressure_gives_zero_force(coarse_results, packing):
    cm, ref = coarse_results[packing]
    p0 = 5.0
    res = solve_mesh(cm, StokesParams(solver="direct", dp=0.0, p_out=p0))
    assert np.isnan(res.small_drag_normalized)  # no ΔP·L² to normalise by
    assert np.isnan(res.balance_error) and np.isnan(res.balance_error_variational)
    # exact in the discrete problem too (no inverted curved cell, exact quadrature of the
    # divergence terms): an inverted cell once made this flow a few % of a 1 Pa drop's
    small = np.array(res.force("small").F)
    assert np.abs(small).max() / p0 < 1e-9 * abs(ref.small_drag)
    assert abs(res.flux) / p0 < 1e-9 * abs(ref.flux)
    # the packing as a whole: p0 × (inlet − outlet fluid area), which differ by the
    # discretisation of the holes cut by the spheres (~1e-8 L²)
    assert abs(sum(f.F[1] for f in res.forces)) / p0 < 1e-6 * ref.total_force


@pytest.mark.fem
def test_small_sphere_on_mirror_planes_has_no_transverse_force(coarse_results):
    # SC small sphere at the cell centre: on the mirror planes x = L/2 and z = L/2
    _, res = coarse_results["SC"]
    F = np.array(res.force("small").F)
    assert abs(F[0]) < 1e-2 * F[1] and abs(F[2]) < 1e-2 * F[1]


@pytest.mark.fem
def test_small_sphere_drag_between_cgm_bounds_sc_centre(coarse_results):
    # study (Fig. 5.6): at d/D = 0.2 the FEM drag lies near CGM-S, well above CGM-V
    # (here CGM-V ~ 0.001, CGM-S ~ 0.005; production gives 0.92 CGM-S)
    _, res = coarse_results["SC"]
    f = UnitCell.from_params("SC", **CASES["SC"]).features()
    drag = res.small_drag_normalized
    assert 3 * f["cgm_v"] < drag < f["cgm_s"]
    assert drag == pytest.approx(f["cgm_s"], rel=0.15)


@pytest.mark.fem
def test_iterative_solver_reproduces_direct_forces_with_few_iterations(coarse_results):
    # GMRES + block upper-triangular preconditioner (benchmarks/bench_iterative.py): the same
    # forces as MUMPS, and iterations that barely grow with the mesh
    cm, ref = coarse_results["BCC"]
    res = solve_mesh(cm, StokesParams(solver="iterative"))
    assert res.solver.kind == "iterative" and res.solver.converged_reason > 0
    assert res.solver.residual < 1e-9
    for fi, fd in zip(res.forces, ref.forces, strict=True):
        np.testing.assert_allclose(fi.F, fd.F, rtol=1e-6, atol=1e-6 * abs(fd.F[1]))
    assert res.small_drag_normalized == pytest.approx(ref.small_drag_normalized, rel=1e-6)
    assert res.balance_error_variational < 1e-7
    # an outlet pressure of 1e6 ΔP (1 atm against a 0.1 Pa drop) loosens neither the stopping
    # test nor the residual check: the solve is made with the datum 0, then shifted
    hi = solve_mesh(cm, StokesParams(solver="iterative", p_out=1e6))
    # (the force residual then sums terms of p_out × areas that cancel to a drag share of
    # 6e-3: round-off ~ 1e6 / 6e-3 × 2e-16 ≈ 4e-8; a datum left in the solve gave 1e-5)
    assert hi.small_drag_normalized == pytest.approx(res.small_drag_normalized, rel=2e-7)
    assert hi.flux == pytest.approx(res.flux, rel=1e-8) and hi.solver.residual < 1e-9
    assert hi.balance_error_variational < 1e-7
    coarser = mesh_cell(UnitCell.from_params("BCC", **CASES["BCC"]), MeshParams(scale=2.5))
    res_c = solve_mesh(coarser, StokesParams(solver="iterative"))
    assert res.n_dofs > 2 * res_c.n_dofs
    assert res.solver.iterations < 1.5 * res_c.solver.iterations


@pytest.mark.fem
def test_iterative_solver_raises_when_it_does_not_converge(coarse_results):
    cm, _ = coarse_results["BCC"]
    with pytest.raises(RuntimeError, match="did not converge"):
        solve_mesh(cm, StokesParams(solver="iterative", max_it=5))


@pytest.mark.fem
def test_upper_triangle_storage_gives_the_full_matrix_forces(coarse_results):
    # SBAIJ (the default) hands MUMPS the same symmetric matrix as AIJ: the same LDL^T
    cm, ref = coarse_results["BCC"]
    full = solve_mesh(cm, StokesParams(solver="direct", symmetric_storage=False))
    assert ref.params.symmetric_storage and ref.solver.kind == "direct"
    for a, b in zip(ref.forces, full.forces, strict=True):
        np.testing.assert_allclose(a.F, b.F, rtol=1e-10, atol=1e-14 * ref.total_force)
    assert full.solver.residual < 1e-12 and ref.solver.residual < 1e-12


@pytest.mark.fem
def test_out_of_core_direct_solve_gives_the_in_core_forces(coarse_results, tmp_path, monkeypatch):
    import os
    import subprocess
    import sys
    import time

    cm, ref = coarse_results["BCC"]
    monkeypatch.setenv("MUMPS_OOC_TMPDIR", str(tmp_path))
    # a prefix inherited from a parent process is renamed after this one
    monkeypatch.setenv("MUMPS_OOC_PREFIX", "dragnet-mumps-1-")
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    from dragnet.stokes._solver import _mumps_out_of_core_env, _ooc_host

    host = _ooc_host()
    stale = tmp_path / f"dragnet-mumps-{host}-{dead}-_mumps_0_abc"  # left by a killed process
    mine = tmp_path / f"dragnet-mumps-{host}-{os.getpid()}-_mumps_0_xyz"
    # a dead pid here may be a live process of another node sharing the scratch directory
    other = tmp_path / f"dragnet-mumps-{host}x-{dead}-_mumps_0_abc"
    # a dead pid's file that is still fresh may be a live process's of another PID namespace
    fresh = tmp_path / f"dragnet-mumps-{host}-{dead}-_mumps_0_new"
    for f in (stale, mine, other, fresh):
        f.write_bytes(b"x")
    old = time.time() - 3600
    for f in (stale, mine, other):
        os.utime(f, (old, old))
    assert ref.solver.ksp == "preonly+ldlt(mumps)"  # below the default threshold
    res = solve_mesh(cm, StokesParams(solver="direct", out_of_core_dofs=0))
    assert res.solver.ksp == "preonly+ldlt(mumps,ooc)"
    assert os.environ["MUMPS_OOC_PREFIX"] == f"dragnet-mumps-{host}-{os.getpid()}-"
    for fo, fi in zip(res.forces, ref.forces, strict=True):
        np.testing.assert_allclose(fo.F, fi.F, rtol=1e-10, atol=1e-12 * abs(fi.F[1]))
    assert not stale.exists() and mine.exists() and other.exists() and fresh.exists()
    # MUMPS removed its own factor files
    names = sorted(f.name for f in tmp_path.iterdir())
    assert names == sorted([mine.name, other.name, fresh.name])
    with pytest.raises(ValueError, match="out_of_core_dofs=-1"):
        StokesParams(out_of_core_dofs=-1)
    monkeypatch.setenv("MUMPS_OOC_PREFIX", "mine-")  # the user's own prefix is kept
    _mumps_out_of_core_env()
    assert os.environ["MUMPS_OOC_PREFIX"] == "mine-"


@pytest.mark.fem
@pytest.mark.parametrize("out_of_core_dofs", [0, 10**9])
def test_direct_solver_options_reach_mumps_in_and_out_of_core(coarse_results, out_of_core_dofs):
    # -dragnet_direct_mat_mumps_icntl_23 1 caps MUMPS's working memory at 1 MB: the
    # factorisation must fail, whether the factors stay in memory or go to disk (the option
    # prefix was once set after the out-of-core factor matrix existed, and was then ignored)
    from petsc4py import PETSc

    cm, _ = coarse_results["BCC"]
    opts = PETSc.Options()
    opts.setValue("dragnet_direct_mat_mumps_icntl_23", 1)
    try:  # PETSc's error, or the solver's RuntimeError on MUMPS's failed factorisation
        with pytest.raises((PETSc.Error, RuntimeError)):
            solve_mesh(cm, StokesParams(solver="direct", out_of_core_dofs=out_of_core_dofs))
    finally:
        opts.delValue("dragnet_direct_mat_mumps_icntl_23")
    res = solve_mesh(cm, StokesParams(solver="direct", out_of_core_dofs=out_of_core_dofs))
    assert res.solver.residual < 1e-12


@pytest.mark.fem
@pytest.mark.parametrize("out_of_core_dofs", [0, 10**9])
def test_block_low_rank_factors_are_recorded_and_close(coarse_results, out_of_core_dofs):
    # MUMPS's block low-rank factorisation (icntl_35, tolerance cntl_7; the datasets' sweeps
    # may use it for speed): forces within ~the tolerance of the full-rank ones, its residual
    # of that order, and the solver description says so
    from petsc4py import PETSc

    cm, ref = coarse_results["SC"]
    opts = PETSc.Options()
    opts.setValue("dragnet_direct_mat_mumps_icntl_35", 2)
    opts.setValue("dragnet_direct_mat_mumps_cntl_7", 1e-8)
    try:
        res = solve_mesh(cm, StokesParams(solver="direct", out_of_core_dofs=out_of_core_dofs))
    finally:
        opts.delValue("dragnet_direct_mat_mumps_icntl_35")
        opts.delValue("dragnet_direct_mat_mumps_cntl_7")
    assert res.solver.ksp.endswith(",blr 1e-08)"), res.solver.ksp
    assert "blr" not in ref.solver.ksp and ref.solver.residual < 1e-12
    assert 1e-12 < res.solver.residual < 1e-6  # approximate factors (full rank: ~1e-15)
    assert res.small_drag_normalized == pytest.approx(ref.small_drag_normalized, rel=1e-6)
    assert res.balance_error_variational < 1e-6


@pytest.mark.parametrize(
    ("kw", "needle"),
    [
        (dict(mode="slip"), "mode='slip' is not one of"),
        (dict(solver="lu"), "solver='lu' is not one of"),
        (dict(mu=0.0), "mu=0.0 must be a finite viscosity > 0"),
        (dict(mu="1e-3"), "mu='1e-3' must be a real number"),
        (dict(rtol=1.0), r"rtol=1.0 must be in \(0, 1e-08\]"),
        (dict(rtol=1e-4, solver="iterative"), r"rtol=0.0001 must be in \(0, 1e-08\]"),
        (dict(mode="periodic", p_out=1e5), "p_out=100000.0 has no meaning in mode='periodic'"),
        (dict(dp=float("inf")), "dp=inf must be finite"),
        (dict(max_it=2.5), "max_it=2.5 must be an integer >= 1"),
        (dict(max_it=True), "max_it=True must be an integer >= 1"),
        (dict(direct_max_dofs=float("nan")), "direct_max_dofs=nan must be an integer >= 0"),
        (dict(out_of_core_dofs=-1), "out_of_core_dofs=-1 must be an integer >= 0"),
        (dict(symmetric_storage=1), "symmetric_storage=1 must be True or False"),
    ],
)
def test_stokes_params_refuse_bad_values(kw, needle):
    with pytest.raises(ValueError, match=needle):
        StokesParams(**kw)


def test_stokes_params_take_numpy_numbers():
    p = StokesParams(mu=np.float32(1e-3), dp=np.int64(2), max_it=np.int64(10))
    assert type(p.mu) is float and type(p.dp) is float and type(p.max_it) is int
    assert p.dp == 2.0 and p.max_it == 10


def test_richardson_recovers_known_order():
    f = [1 + 0.3 * h**2 for h in (1.0, 1 / 1.3, 1 / 1.69)]
    p, finf, assumed = richardson(*f, 1.3)
    assert p == pytest.approx(2, rel=1e-9) and finf == pytest.approx(1, rel=1e-12)
    assert not assumed
    # unequal ratios (what scaled size fields give): the same exact recovery
    h = (1.0, 1 / 1.14, 1 / (1.14 * 1.17))
    f = [1 + 0.3 * x**1.5 for x in h]
    p, finf, assumed = richardson(*f, (1.14, 1.17))
    assert p == pytest.approx(1.5, rel=1e-9) and finf == pytest.approx(1, rel=1e-12)
    assert not assumed


def test_richardson_clamps_low_orders_and_falls_back_on_oscillation():
    # increments shrinking slowly (p = 0.3): extrapolated with the clamped 0.5, which is more
    # cautious than an assumed 2 (the former rule)
    f = [1 + 0.3 * x**0.3 for x in (1.0, 1 / 1.2, 1 / 1.44)]
    p, finf, assumed = richardson(*f, 1.2)
    assert p == pytest.approx(0.3, rel=1e-9) and assumed
    assert finf == pytest.approx(f[2] + (f[2] - f[1]) / (1.2**0.5 - 1), rel=1e-12)
    assert abs(finf - f[2]) > abs(f[2] + (f[2] - f[1]) / (1.2**2 - 1) - f[2])
    # increments growing (a negative observed order): clamped to 0.5 as well
    p, finf, assumed = richardson(1.0, 1.001, 1.005, 1.2)
    assert p < 0 and assumed and finf == pytest.approx(1.005 + 0.004 / (1.2**0.5 - 1))
    # oscillation: no observed order, the fallback one
    p, finf, assumed = richardson(1.0, 1.01, 1.0, 1.2, fallback_order=2.0)
    assert math.isnan(p) and assumed and finf == pytest.approx(1.0 - 0.01 / 0.44)
    with pytest.raises(ValueError, match=r"ratio 1.0 must be finite and in \(1, 100\]"):
        richardson(1.0, 1.1, 1.2, 1.0)
    with pytest.raises(ValueError, match="fallback_order=0"):
        richardson(1.0, 1.1, 1.2, 1.2, fallback_order=0)


def test_analyse_levels_uses_effective_ratios_and_gci():
    # h ∝ N^(-1/3): the cell counts, not the nominal scales, give the ratios
    cells = [10_000, 15_000, 23_000]
    h = [n ** (-1 / 3) for n in cells]
    levels = [
        ConvergenceLevel(
            scale=s,
            n_cells=n,
            n_dofs=6 * n,
            drag=2.0 * (1 + 40.0 * x**2),
            drag_surface=0.0,
            balance_error=0.0,
            error_estimate=float("nan"),
            wall_time_s=1.0,
        )
        for s, n, x in zip((1.0, 1 / 1.2, 1 / 1.44), cells, h, strict=True)
    ]
    st = analyse_levels(levels)
    assert st.order == pytest.approx(2, rel=1e-9) and not st.assumed_order
    assert st.extrapolated == pytest.approx(2.0, rel=1e-12)
    assert st.ratios == pytest.approx(((1.5) ** (1 / 3), (23 / 15) ** (1 / 3)))
    assert st.behaviour == "converging" and st.safety_factor == 1.25
    for lv, x in zip(st.levels, h, strict=True):
        assert lv.error_estimate == pytest.approx(40.0 * x**2, rel=1e-9)
        assert lv.gci == pytest.approx(1.25 * lv.error_estimate)
    # the two finest alike: flat, the finest is the extrapolation, the order an assumed
    # one, and no level claims an error estimate (a tie is likelier cancelling errors)
    same = dataclasses.replace(levels[2], drag=levels[1].drag)
    flat = analyse_levels([*levels[:2], same])
    assert flat.behaviour == "flat" and flat.assumed_order and flat.safety_factor == 3.0
    assert flat.extrapolated == levels[1].drag
    assert all(math.isnan(lv.error_estimate) and math.isnan(lv.gci) for lv in flat.levels)
    # unequal ratios: order 2 with e1 / e2 < 1 is converging, not "diverging"
    uneq = [
        dataclasses.replace(lv, drag=2.0 * (1 + 40.0 * hh**2))
        for lv, hh in zip(levels, (1.0, 1 / 1.05, 1 / (1.05 * 1.3)), strict=True)
    ]
    st = analyse_levels(uneq, ratios=(1.05, 1.3))
    e1, e2 = uneq[0].drag - uneq[1].drag, uneq[1].drag - uneq[2].drag
    assert abs(e1) < abs(e2) and st.order == pytest.approx(2, rel=1e-9)
    assert st.behaviour == "converging"
    with pytest.raises(ValueError, match="finer and finer"):
        analyse_levels(levels[::-1])
    # bad input named (not a ZeroDivisionError, nor a silent "diverging" order from a NaN)
    with pytest.raises(ValueError, match="fallback_order=0.0 must be finite and > 0"):
        analyse_levels(levels, fallback_order=0)
    nan = dataclasses.replace(levels[0], drag=float("nan"))
    with pytest.raises(ValueError, match="the levels' values must be finite, got nan"):
        analyse_levels([nan, *levels[1:]])
    with pytest.raises(ValueError, match="refinement ratio 1000000.0 must be finite and in"):
        richardson(1.0, 0.5, 0.25, 1e6)


def test_convergence_study_can_refine_the_skeleton_alone(monkeypatch):
    # refine="skeleton" scales h_large only (everything else as the base) and uses the
    # nominal ratios: a drag 2 (1 + 40 h_large²) gives order 2 and the limit 2 exactly
    import types

    import dragnet.stokes
    from dragnet.stokes import convergence_study
    from dragnet.unitcells import RESOLUTIONS

    base = RESOLUTIONS["production"]
    seen = []

    def fake_solve(cell, mp, params):
        seen.append(mp)
        h = mp.h_large
        return types.SimpleNamespace(
            mesh=types.SimpleNamespace(n_cells=int(1e3 / h)),  # ~h⁻¹: not h⁻³
            n_dofs=0,
            small_drag_normalized=2.0 * (1 + 40.0 * h**2),
            small_drag_surface_normalized=0.0,
            balance_error=0.0,
            timings=types.SimpleNamespace(total=0.0),
        )

    monkeypatch.setattr(dragnet.stokes, "solve", fake_solve)
    cell = UnitCell.from_params("SC", **CASES["SC"])
    st = convergence_study(cell, base, 3, 1.25, 1.0, refine="skeleton")
    assert [mp.h_large for mp in seen] == pytest.approx([base.h_large / 1.25**k for k in range(3)])
    assert all(dataclasses.replace(mp, h_large=base.h_large) == base for mp in seen)
    assert [lv.scale for lv in st.levels] == pytest.approx([1.0, 0.8, 0.64])
    assert st.ratios == pytest.approx((1.25, 1.25)) and not st.assumed_order
    assert st.order == pytest.approx(2.0, rel=1e-9)
    assert st.extrapolated == pytest.approx(2.0, rel=1e-12)
    with pytest.raises(ValueError, match="refine='mesh' must be 'all' or 'skeleton'"):
        convergence_study(cell, base, refine="mesh")


@pytest.mark.fem
@pytest.mark.mpi
def test_serial_and_two_ranks_agree(mpirun):
    # the CLI prints the JSON on rank 0 only; same gmsh mesh (built on rank 0), same direct solve
    args = [
        "-m",
        "dragnet",
        "solve",
        "--packing",
        "SC",
        "--d",
        "0.001",
        "--pos",
        "0.005",
        "0.005",
        "0.005",
        "--resolution",
        "coarse",
        "--solver",
        "direct",
        "--json",
    ]
    out = mpirun(2, args)
    assert out.returncode == 0, out.stderr[-3000:]
    rec = json.loads(out.stdout)
    assert rec["n_ranks"] == 2
    # the CLI contract of `dragnet solve --json`
    for key in (
        "forces",
        "small_drag",
        "small_drag_normalized",
        "cgm_v",
        "cgm_s",
        "flux",
        "permeability",
        "porosity",
        "balance_error",
        "n_cells",
        "n_dofs",
        "iterations",
        "wall_time_s",
    ):
        assert key in rec, key
    assert rec["small_drag_normalized"] == pytest.approx(rec["small_drag"] / 1e-4, rel=1e-12)
    assert (rec["resolution"], rec["mirror"]) == ("coarse", "none")  # as a dataset CSV says
    small = next(f for f in rec["forces"] if f["name"] == "small")
    assert rec["small_drag"] == small["F"][1]
    assert rec["permeability"] == pytest.approx(1e-3 * rec["flux"] / L**2 * L / 1.0, rel=1e-12)
    serial = solve(
        UnitCell.from_params("SC", **CASES["SC"]), "coarse", StokesParams(solver="direct")
    )
    assert rec["n_dofs"] == serial.n_dofs
    for f, g in zip(rec["forces"], serial.forces, strict=True):
        assert f["name"] == g.name
        np.testing.assert_allclose(f["F"], g.F, rtol=1e-6, atol=1e-6 * abs(g.F[1]))
        np.testing.assert_allclose(f["F_surface"], g.F_surface, rtol=1e-6, atol=1e-6 * abs(g.F[1]))
        assert f["cut_correction"] == pytest.approx(g.cut_correction, rel=1e-9, abs=1e-15)
    assert rec["flux"] == pytest.approx(serial.flux, rel=1e-6)
    # the quantities a rank-0-only sum would get wrong: integrals over the whole mesh
    assert rec["porosity"] == pytest.approx(serial.porosity, rel=1e-9)
    assert rec["balance_error"] == pytest.approx(serial.balance_error, rel=1e-6, abs=1e-9)
    assert rec["balance_error_faces"] == pytest.approx(serial.balance_error_faces, abs=1e-9)
    for name, F in serial.face_forces.items():
        np.testing.assert_allclose(rec["face_forces"][name], F, rtol=1e-6, atol=1e-9 * L**2)


def _sc_array(c):
    a = (c * 3 / (32 * math.pi)) ** (1 / 3) * L
    return a, UnitCell.from_params("SC", skeleton_radius=a)


@pytest.mark.fem
def test_hasimoto_sangani_acrivos_periodic_mode_and_periodicity():
    c = 0.1
    a, cell = _sc_array(c)
    cm = mesh_cell(cell, MeshParams(scale=0.8), periodic=True)
    res = solve_mesh(cm, StokesParams(mode="periodic", solver="iterative"), keep_fields=True)
    K = (res.params.dp * L**2 / 8) / (6 * math.pi * res.params.mu * a * res.superficial_velocity)
    assert K == pytest.approx(hasimoto_K(c), rel=0.01)
    assert res.balance_error_variational < 1e-9
    # periodic to 1e-10: every dof on an upper face equals its image on the lower face
    from scipy.spatial import cKDTree

    u, p = res.fields
    for f, bs in ((u, 3), (p, 1)):
        x = f.function_space.tabulate_dof_coordinates()
        vals = f.x.array.reshape(-1, bs)[: len(x)]
        tree = cKDTree(x)
        n_checked = 0
        for axis in range(3):
            upper = np.flatnonzero(np.abs(x[:, axis] - L) < 1e-9 * L)
            img = x[upper].copy()
            img[:, axis] -= L
            dist, j = tree.query(img)
            assert dist.max() < 1e-9 * L  # matching face meshes
            scale = np.abs(vals).max()
            assert np.abs(vals[upper] - vals[j]).max() < 1e-10 * scale
            n_checked += len(upper)
        assert n_checked > 100


@pytest.mark.fem
def test_cell_and_periodic_modes_agree_for_the_skeleton():
    # the mirror-plane cell is an exact model of the infinite array (SPEC §2)
    _, cell = _sc_array(0.2)
    rc = solve(cell, COARSE, StokesParams(solver="direct"))
    rp = solve(cell, COARSE, StokesParams(mode="periodic", solver="iterative"))
    assert rp.permeability == pytest.approx(rc.permeability, rel=0.01)
