"""Meshes of the three packings: volumes, areas, physical groups and file export."""

import math
from dataclasses import replace

import numpy as np
import pytest

from dragnet.unitcells import FACES, MeshParams, UnitCell

L = 0.01
#: the demo's cells: one small sphere per packing
CASES = {
    "SC": (1e-3, (5e-3, 5e-3, 5e-3)),
    "BCC": (1e-3, (5e-3, 1e-3, 1e-3)),
    "FCC": (5e-4, (5e-3, 5e-3, 5e-3)),
}
#: coarse (= RESOLUTIONS["coarse"]): about 6 s (SC), 1 s (BCC), 7 s (FCC) of meshing
PARAMS = MeshParams(scale=1.6)


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """Each cell meshed once for the whole module, with its .msh export."""
    from dragnet.unitcells import mesh_cell

    out = {}
    d = tmp_path_factory.mktemp("msh")
    for packing, (dia, pos) in CASES.items():
        cell = UnitCell.from_params(packing, d=dia, center=pos)
        msh = d / f"{packing}.msh"
        out[packing] = (mesh_cell(cell, PARAMS, msh_path=msh), msh)
    return out


@pytest.fixture(params=list(CASES))
def cm(request, meshes):
    return meshes[request.param][0]


def _integrate(mesh, measure) -> float:
    """∫ 1 over ``measure`` on ``mesh``, summed over ranks."""
    from dolfinx import fem
    from mpi4py import MPI

    one = fem.Constant(mesh, 1.0)
    local = fem.assemble_scalar(fem.form(one * measure))
    return mesh.comm.allreduce(local, op=MPI.SUM)


def _ds(cm):
    import ufl

    return ufl.Measure("ds", domain=cm.mesh, subdomain_data=cm.facet_tags)


@pytest.mark.fem
def test_fluid_volume_matches_analytic_porosity(cm):
    import ufl

    cell = cm.cell
    vol = _integrate(cm.mesh, ufl.dx(domain=cm.mesh))
    ref = cell.porosity() * L**3
    assert vol == pytest.approx(ref, rel=2e-3)
    # gmsh's measure (exact Gauss4 rule on the curved cells) agrees with dolfinx's default rule
    assert cm.stats.fluid_volume == pytest.approx(vol, rel=1e-4)
    assert cm.stats.geometric_volume == pytest.approx(ref, rel=1e-6)


@pytest.mark.fem
def test_sphere_areas_match_analytic(cm):
    assert cm.stats.order == 2 and cm.mesh.geometry.cmap.degree == 2
    cell, ds = cm.cell, _ds(cm)
    for name, tag in cm.tags.spheres.items():
        ref = cell.small_area if name == "small" else cell.large_areas[name]
        area = _integrate(cm.mesh, ds(tag))
        assert area == pytest.approx(ref, rel=5e-3), name


@pytest.mark.fem
def test_physical_groups_cover_the_boundary_once(cm):
    from dolfinx.mesh import exterior_facet_indices

    cell, ft = cm.cell, cm.facet_tags
    names = {s.name for s in cell.large} | {"small"}
    assert set(cm.tags.spheres) == names
    assert set(cm.tags.faces) == set(FACES)
    groups = {**cm.tags.spheres, **cm.tags.faces}
    assert len(set(groups.values())) == len(groups)  # distinct tags
    assert cm.tags.fluid not in groups.values()
    for name, tag in groups.items():
        n = cm.mesh.comm.allreduce(int(np.count_nonzero(ft.values == tag)))
        assert n > 0, f"physical group {name!r} (tag {tag}) has no facet"
    assert set(np.unique(ft.values)) <= set(groups.values())
    assert ft.dim == cm.mesh.topology.dim - 1
    # no facet twice, and every exterior facet carries a tag
    assert len(np.unique(ft.indices)) == len(ft.indices)
    tdim = cm.mesh.topology.dim
    cm.mesh.topology.create_connectivity(tdim - 1, tdim)
    ext = exterior_facet_indices(cm.mesh.topology)
    assert np.isin(ext, ft.indices).all()
    assert np.isin(ft.indices, ext).all()  # only boundary facets are tagged
    assert np.all(cm.cell_tags.values == cm.tags.fluid)


@pytest.mark.fem
@pytest.mark.parametrize("face", ["inlet", "outlet"])
def test_inlet_outlet_areas(cm, face):
    cell = cm.cell
    ref = L**2 - sum(cell.cut_areas(face).values())
    area = _integrate(cm.mesh, _ds(cm)(cm.tags.faces[face]))
    assert area == pytest.approx(ref, rel=5e-3)


@pytest.mark.fem
def test_lateral_faces_are_periodic_images(cm):
    # x0/x1 and z0/z1 carry the same sections (the skeleton is periodic); equal areas
    ds = _ds(cm)
    a = {f: _integrate(cm.mesh, ds(cm.tags.faces[f])) for f in ("x0", "x1", "z0", "z1")}
    assert a["x0"] == pytest.approx(a["x1"], rel=5e-3)
    assert a["z0"] == pytest.approx(a["z1"], rel=5e-3)
    assert all(0 < v < L**2 for v in a.values())


@pytest.mark.fem
def test_write_xdmf_and_msh(meshes, tmp_path):
    from dolfinx.io import XDMFFile

    cm, msh = meshes["BCC"]
    assert msh.is_file() and msh.stat().st_size > 0
    head = msh.read_text(errors="replace")[:20000]
    assert head.startswith("$MeshFormat")
    assert '"small"' in head and '"inlet"' in head and '"fluid"' in head  # $PhysicalNames
    path = cm.write_xdmf(tmp_path / "cell.xdmf")
    assert path.is_file() and path.with_suffix(".h5").is_file()
    with XDMFFile(cm.mesh.comm, str(path), "r") as f:
        mesh = f.read_mesh(name="mesh")
        mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
        ft = f.read_meshtags(mesh, name="facet_tags")
    imap = mesh.topology.index_map(mesh.topology.dim)
    assert imap.size_global == cm.mesh.topology.index_map(3).size_global
    assert mesh.geometry.cmap.degree == 2
    n_tagged = mesh.comm.allreduce(len(ft.values))
    assert n_tagged == cm.mesh.comm.allreduce(len(cm.facet_tags.values))
    assert set(np.unique(ft.values)) == set(np.unique(cm.facet_tags.values))
    # the file's mesh has the same volume
    import ufl

    vol = _integrate(mesh, ufl.dx(domain=mesh))
    assert vol == pytest.approx(_integrate(cm.mesh, ufl.dx(domain=cm.mesh)), rel=1e-9)
    assert math.isfinite(vol)


def test_mesh_params_reject_an_unknown_2d_algorithm_and_a_bad_precision():
    with pytest.raises(ValueError, match=r"algorithm2d=3 must be one of \[1, 2, 5, 6, 7, 8\]"):
        MeshParams(algorithm2d=3)
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(ValueError, match="lc_integration_precision=.* must be in"):
            MeshParams(lc_integration_precision=bad)
    # the defaults are gmsh's own settings before these fields existed: older records'
    # mesh_params (without them) describe the same meshes
    mp = MeshParams()
    assert (mp.algorithm2d, mp.lc_integration_precision) == (6, 1e-9)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(algorithm3d=99), r"algorithm3d=99 must be one of \[1, 3, 4, 7, 9, 10\]"),
        (dict(algorithm3d="hxt"), "algorithm3d='hxt' must be one of"),
        (dict(order=True), "order=True must be one of"),
        (dict(threads=1.5), "threads=1.5 must be an integer >= 1"),
        (dict(threads="2"), "threads='2' must be an integer >= 1"),
        (dict(h_bulk=True), "h_bulk=True must be a finite number > 0"),
    ],
)
def test_mesh_params_name_the_bad_value(kw, match):
    with pytest.raises(ValueError, match=match):
        MeshParams(**kw)


def test_mesh_params_take_numpy_numbers():
    mp = MeshParams(order=np.int64(2), h_bulk=np.float32(0.15), threads=np.int64(1))
    assert mp == MeshParams(h_bulk=float(np.float32(0.15)))
    assert type(mp.order) is int and type(mp.h_bulk) is float


@pytest.mark.fem
def test_fast_resolution_meshes_the_cell_with_fewer_cells_and_the_right_volume():
    from dragnet.unitcells import RESOLUTIONS, mesh_cell

    dia, pos = CASES["BCC"]
    cell = UnitCell.from_params("BCC", d=dia, center=pos)
    fast = mesh_cell(cell, RESOLUTIONS["fast"].refined(1.6))
    prod = mesh_cell(cell, RESOLUTIONS["production-v1"].refined(1.6))
    assert fast.stats.n_cells < prod.stats.n_cells
    ref = cell.porosity() * cell.L**3
    for cm in (fast, prod):
        assert cm.stats.fluid_volume == pytest.approx(ref, rel=2e-3)
        assert cm.stats.quality_min > 0


@pytest.mark.fem
@pytest.mark.parametrize("order", [1, 2])
def test_jacobian_determinants_match_gmsh(order):
    # the inverted-cell check and MeshStats.fluid_volume use a numpy evaluation of det J;
    # it must agree with gmsh's own getJacobians (and flag the same cells)
    import gmsh

    from dragnet.unitcells import RESOLUTIONS
    from dragnet.unitcells._gmsh import _tet_dets, build, gmsh_session, set_size_field

    dia, pos = CASES["FCC"]
    cell = UnitCell.from_params("FCC", d=dia, center=pos)
    with gmsh_session():
        gmsh.model.add("jac")
        build(gmsh.model, cell)
        set_size_field(gmsh.model, cell, RESOLUTIONS["coarse"])
        for k in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
            gmsh.option.setNumber(f"Mesh.{k}", 0)
        gmsh.model.mesh.generate(3)
        if order == 2:
            gmsh.model.mesh.setOrder(2)
        et = 11 if order == 2 else 4
        pts, _ = gmsh.model.mesh.getIntegrationPoints(et, "Gauss6")
        _, ref, _ = gmsh.model.mesh.getJacobians(et, pts)
        mine = _tet_dets(gmsh.model, et, pts)
    ref = np.asarray(ref).reshape(mine.shape)
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.max(np.abs(mine - ref) / scale) < 1e-10
    assert np.array_equal(mine.min(axis=1) <= 0, ref.min(axis=1) <= 0)
    if order == 2:  # curved cells exist, so the P2 branch ran
        assert np.ptp(ref, axis=1).max() > 1e-6 * scale.max()


def test_packing_scale_validates_and_survives_json():
    import dataclasses
    import json

    from dragnet.unitcells import RESOLUTIONS

    mp = MeshParams(scale=1.5, packing_scale=[["FCC", 0.8]])  # as read back from a record
    assert mp.packing_scale == (("FCC", 0.8),)
    assert (mp.scale_for("FCC"), mp.scale_for("SC")) == (1.5 * 0.8, 1.5)
    assert MeshParams(**json.loads(json.dumps(dataclasses.asdict(mp)))) == mp
    for field in ("packing_scale", "packing_h_large"):
        for bad, match in (
            ((("HCP", 0.8),), "must be SC, BCC or FCC"),
            ((("SC", 0.0),), "factor a finite number > 0"),
            ((("SC", 0.8), ("SC", 0.9)), "names a packing twice"),
            (("SC",), "must be \\(packing, factor\\) pairs"),
        ):
            with pytest.raises(ValueError, match=f"{field}.*{match}"):
                MeshParams(**{field: bad})
    # "production-v2" = "fast" at the 0.83x level of its convergence study on SC and FCC only
    acc, fast = RESOLUTIONS["production-v2"], RESOLUTIONS["fast"]
    for p in ("SC", "FCC"):
        assert acc.scale_for(p) == fast.refined(1 / 1.2).scale
    assert acc.scale_for("BCC") == fast.scale
    # ... with the large spheres' size halved on FCC (its throats converge slowest)
    assert acc.for_packing("FCC").h_large == fast.h_large / 2
    assert acc.for_packing("SC").h_large == acc.for_packing("BCC").h_large == fast.h_large
    # "production": "production-v2" with the large spheres' size x 0.5 on SC, x 0.6 on BCC
    prod = RESOLUTIONS["production"]
    assert prod.for_packing("FCC") == acc.for_packing("FCC")
    for p, f in (("SC", 0.5), ("BCC", 0.6)):
        assert prod.for_packing(p) == replace(acc.for_packing(p), h_large=fast.h_large * f)


def test_for_packing_folds_the_per_packing_factors():
    mp = MeshParams(
        scale=1.5, h_large=0.06, packing_scale=[["FCC", 0.8]], packing_h_large=[["FCC", 0.5]]
    )
    fcc, sc = mp.for_packing("FCC"), mp.for_packing("SC")
    assert (fcc.scale, fcc.h_large) == (1.5 * 0.8, 0.06 * 0.5)
    assert fcc.packing_scale == fcc.packing_h_large == ()
    assert sc == MeshParams(scale=1.5, h_large=0.06)
    # a factor for another packing does not change how this one is meshed
    assert MeshParams(packing_h_large=(("FCC", 0.5),)).for_packing("SC") == MeshParams()


@pytest.mark.fem
def test_packing_h_large_refines_the_large_spheres_of_its_packing_only():
    from dragnet.unitcells import mesh_cell

    dia, pos = CASES["BCC"]
    cell = UnitCell.from_params("BCC", d=dia, center=pos)
    base = MeshParams(scale=2.0)
    by_packing = mesh_cell(cell, replace(base, packing_h_large=(("BCC", 0.8),)))
    direct = mesh_cell(cell, replace(base, h_large=base.h_large * 0.8))
    other = mesh_cell(cell, replace(base, packing_h_large=(("FCC", 0.8),)))
    plain = mesh_cell(cell, base)
    assert by_packing.stats.n_cells == direct.stats.n_cells > plain.stats.n_cells
    assert by_packing.stats.fluid_volume == direct.stats.fluid_volume
    assert other.stats.n_cells == plain.stats.n_cells


@pytest.mark.fem
def test_packing_scale_refines_the_mesh_of_its_packing_only():
    from dragnet.unitcells import mesh_cell

    dia, pos = CASES["BCC"]
    cell = UnitCell.from_params("BCC", d=dia, center=pos)
    by_packing = mesh_cell(cell, MeshParams(scale=2.0, packing_scale=(("BCC", 0.8),)))
    direct = mesh_cell(cell, MeshParams(scale=1.6))
    other = mesh_cell(cell, MeshParams(scale=2.0, packing_scale=(("FCC", 0.8),)))
    plain = mesh_cell(cell, MeshParams(scale=2.0))
    assert by_packing.stats.n_cells == direct.stats.n_cells > plain.stats.n_cells
    assert by_packing.stats.fluid_volume == direct.stats.fluid_volume
    assert other.stats.n_cells == plain.stats.n_cells
