"""Continuum side of the DEM coupling: slab binning, Kozeny–Carman per cell, dolfinx Darcy."""

import numpy as np
import pytest

from dragnet.cgm import (
    GAMMA_W,
    cgm_v_drag,
    kozeny_carman_conductivity,
    specific_surface,
    specific_surface_binary,
)
from dragnet.coupling import (
    FluidForces,
    UniformFlow,
    bin_spheres,
    buoyancy_force,
    cell_index,
    layered_column_head,
    sphere_slab_area,
    sphere_slab_volume,
    stokes_drag,
)

fem = pytest.mark.fem
RHO_S = 2500.0


def sc_lattice(nx, ny, nz, D, z0=0.0):
    """Centres of an SC lattice of touching spheres of diameter D filling [0, nx D] x ..."""
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    return np.column_stack(
        [(i.ravel() + 0.5) * D, (j.ravel() + 0.5) * D, z0 + (k.ravel() + 0.5) * D]
    )


# --- slab–sphere geometry ------------------------------------------------------------------


def test_slab_volume_and_area_against_quadrature():
    r, zc = 1.3e-3, 0.2e-3
    for lo, hi in [(-2e-3, -0.5e-3), (-0.4e-3, 0.9e-3), (0.1e-3, 5e-3), (-9e-3, 9e-3)]:
        z = np.linspace(max(lo, zc - r), min(hi, zc + r), 20001)
        disk = np.pi * np.clip(r**2 - (z - zc) ** 2, 0, None)
        vq = np.sum(0.5 * (disk[1:] + disk[:-1]) * np.diff(z))
        assert sphere_slab_volume(lo, hi, zc, r) == pytest.approx(vq, rel=1e-7)
        # Archimedes: the zone area is 2 pi r times its height
        assert sphere_slab_area(lo, hi, zc, r) == pytest.approx(2 * np.pi * r * (z[-1] - z[0]))
    assert sphere_slab_volume(zc, 1.0, zc, r) == pytest.approx(2 / 3 * np.pi * r**3, rel=1e-14)
    assert sphere_slab_area(-1.0, 1.0, zc, r) == pytest.approx(4 * np.pi * r**2, rel=1e-14)


def test_binning_conserves_volume_and_surface():
    rng = np.random.default_rng(3)
    edges = np.array([0.0, 1e-3, 1.5e-3, 4e-3, 4.2e-3, 7e-3])
    z = rng.uniform(0.5e-3, 6.5e-3, 300)
    r = rng.uniform(0.05e-3, 0.5e-3, 300)
    b = bin_spheres(edges, 1e-4, z, r, RHO_S)
    assert b.solid_volume.sum() == pytest.approx(np.sum(4 / 3 * np.pi * r**3), rel=1e-12)
    assert b.solid_surface.sum() == pytest.approx(np.sum(4 * np.pi * r**2), rel=1e-12)
    # a sphere sticking out of the column counts by its part inside
    b1 = bin_spheres(edges, 1e-4, [edges[-1]], [1e-3], RHO_S)
    assert b1.solid_volume.sum() == pytest.approx(2 / 3 * np.pi * 1e-9, rel=1e-12)
    assert b1.solid_volume[:-2].sum() == 0
    np.testing.assert_array_equal(
        cell_index(edges, [-1, 0, 1e-3, 6.99e-3, 7e-3, 8e-3]), [-1, 0, 1, 4, 4, 5]
    )


def test_sc_layer_porosity_and_binary_specific_surface():
    """Cells one SC layer tall: n = 1 − π/6 − fines; S_s matches eq. 4.12 (4.11 = 4.12)."""
    D, d = 3e-3, 0.3e-3
    coarse = sc_lattice(2, 2, 3, D)
    edges = np.array([0.0, D, 2 * D, 3 * D])
    area = (2 * D) ** 2
    b0 = bin_spheres(edges, area, coarse[:, 2], D / 2, RHO_S)
    np.testing.assert_allclose(b0.porosity, 1 - np.pi / 6, rtol=1e-13)
    np.testing.assert_allclose(b0.specific_surface, 6 / (RHO_S * D), rtol=1e-13)
    # fines in the pore centres of layer 0 (5) and 1 (2), none in layer 2
    fz = np.array([D] * 5 + [2 * D - 0.3 * D] * 2)
    fines_r = np.full(len(fz), d / 2)
    fz[:5] = 0.5 * D + np.linspace(-0.3, 0.3, 5) * D  # wholly inside cell 0
    fz[5:] = 1.5 * D
    z = np.concatenate([coarse[:, 2], fz])
    r = np.concatenate([np.full(len(coarse), D / 2), fines_r])
    b = bin_spheres(edges, area, z, r, RHO_S)
    vf = np.array([5, 2, 0]) * np.pi / 6 * d**3
    vc = 4 * np.pi / 6 * D**3
    cell = area * D
    np.testing.assert_allclose(b.porosity, 1 - (vc + vf) / cell, rtol=1e-13)
    omega = vc / cell
    np.testing.assert_allclose(
        b.specific_surface,
        specific_surface_binary(b.porosity, omega, D / 2, d / 2, RHO_S),
        rtol=1e-12,
    )
    # and eq. 4.11 through dragnet.cgm.specific_surface on the particles of cell 0
    a0 = np.r_[np.full(4, np.pi * D**2), np.full(5, np.pi * d**2)]
    v0 = np.r_[np.full(4, np.pi / 6 * D**3), np.full(5, np.pi / 6 * d**3)]
    assert b.specific_surface[0] == pytest.approx(specific_surface(a0, v0, RHO_S), rel=1e-13)


# --- drag laws (numpy only) ----------------------------------------------------------------


def test_stokes_buoyancy_and_uniform_cgm():
    r = np.array([5e-5, 1e-4])
    v = np.array([[0, 0, -1e-3], [1e-3, 0, 0]])
    f = stokes_drag(r, v, mu=1e-3)
    np.testing.assert_allclose(f[0], [0, 0, 3 * np.pi * 1e-3 * 1e-4 * 1e-3])
    np.testing.assert_allclose(f[1], [-3 * np.pi * 1e-3 * 2e-4 * 1e-3, 0, 0])
    fb = buoyancy_force(r, (0, 0, -9.81), 1000.0)
    np.testing.assert_allclose(fb[:, 2], 1000 * 9.81 * 4 / 3 * np.pi * r**3)
    grad = np.array([0.0, 0.0, 2 * GAMMA_W])
    flow = UniformFlow(driving_gradient=grad, porosity=0.4, specific_surface=8.0, rho_s=RHO_S)
    pos = np.zeros((2, 3))
    fv = FluidForces("cgm_v", flow=flow, buoyancy=False)(pos, r, [0, 1])
    np.testing.assert_allclose(fv, cgm_v_drag(grad, 4 / 3 * np.pi * r**3, 0.4), rtol=1e-14)
    assert np.all(fv[:, 2] < 0)  # head higher at the top: drag downward
    fs = FluidForces("cgm_s", flow=flow, buoyancy=True, force_scale=10.0)(pos, r, [1])
    expect = -grad * 4 * np.pi * r[1] ** 2 / (RHO_S * 0.6 * 8.0) + fb[1]
    np.testing.assert_allclose(fs[0], 10 * expect, rtol=1e-14)
    fst = FluidForces("stokes", flow=UniformFlow(fluid_velocity=(0, 0, 1e-3)))(pos, r, [0], v[:1])
    np.testing.assert_allclose(fst[0, 2], 3 * np.pi * 1e-3 * 1e-4 * 2e-3 + fb[0, 2])
    with pytest.raises(ValueError, match="unknown drag law"):
        FluidForces("ergun")
    with pytest.raises(ValueError, match="porosity"):
        FluidForces("cgm_v")(pos, r, [0])  # still water has no porosity
    custom = FluidForces(lambda ctx: np.ones((len(ctx.dynamic), 3)), buoyancy=False)
    np.testing.assert_array_equal(custom(pos, r, [1]), [[1.0, 1.0, 1.0]])


# --- dolfinx Darcy -------------------------------------------------------------------------


@fem
@pytest.mark.parametrize("refine", [1, 4])
def test_layered_column_matches_series_solution(refine):
    from dragnet.coupling import solve_darcy_column

    edges = np.array([0.0, 0.01, 0.012, 0.03, 0.037, 0.05])
    K = np.array([1e-3, 2e-5, 4e-3, 1e-4, 7e-4])
    hb, ht = 0.01, 0.06
    sol = solve_darcy_column(edges, K, hb, ht, refine=refine)
    exact = layered_column_head(edges, K, hb, ht)
    np.testing.assert_allclose(sol.head, exact, rtol=0, atol=1e-13)
    q = -(ht - hb) / np.sum(np.diff(edges) / K)
    np.testing.assert_allclose(sol.darcy_velocity, q, rtol=1e-10)  # same flux in every layer
    np.testing.assert_allclose(sol.driving_gradient, GAMMA_W * np.diff(exact) / np.diff(edges))
    np.testing.assert_allclose(sol.pressure_gradient, sol.driving_gradient - GAMMA_W)
    np.testing.assert_allclose(sol.pressure, GAMMA_W * (exact - edges))
    # inside a layer the head is linear: the interior nodes lie on the chords
    np.testing.assert_allclose(np.interp(sol.z_nodes, edges, exact), sol.head_nodes, atol=1e-13)
    assert len(sol.z_nodes) == refine * len(K) + 1


@fem
def test_uniform_column_is_linear_and_reusable():
    from dragnet.coupling import DarcyColumn

    edges = np.linspace(0.0, 0.05, 6)
    col = DarcyColumn(edges, head_bottom=0.0, head_top=0.05, refine=2)
    sol = col.solve(1e-3)
    np.testing.assert_allclose(sol.head, np.linspace(0, 0.05, 6), atol=1e-14)
    np.testing.assert_allclose(sol.head_gradient, 1.0, rtol=1e-12)
    np.testing.assert_allclose(sol.darcy_velocity, -1e-3, rtol=1e-12)
    col.head_top = 0.1  # boundary values and K can change between solves
    sol2 = col.solve(np.full(5, 2e-3))
    np.testing.assert_allclose(sol2.darcy_velocity, -4e-3, rtol=1e-12)
    assert col.head_top == pytest.approx(0.1)
    with pytest.raises(ValueError, match="conductivity"):
        col.solve([1e-3, 0, 1e-3, 1e-3, 1e-3])
    # a NaN head would give NaN gradients, hence NaN forces in YADE: refused by name
    with pytest.raises(ValueError, match="head_top = nan must be a finite head in m"):
        col.head_top = float("nan")
    assert col.head_top == pytest.approx(0.1)
    with pytest.raises(ValueError, match="head_bottom = inf"):
        DarcyColumn(edges, head_bottom=float("inf"), head_top=0.05)
    with pytest.raises(ValueError, match="refine must be an integer >= 1.*2.7"):
        DarcyColumn(edges, head_bottom=0.0, head_top=0.05, refine=2.7)


@fem
def test_seepage_column_kozeny_carman_per_cell():
    from dragnet.coupling import SeepageColumn

    D, d = 3e-3, 0.3e-3
    coarse = sc_lattice(2, 2, 4, D)
    rng = np.random.default_rng(1)
    fines = np.column_stack(
        [rng.uniform(0, 2 * D, 60), rng.uniform(0, 2 * D, 60), rng.uniform(0.2 * D, 3.8 * D, 60)]
    )
    pos = np.vstack([coarse, fines])
    r = np.r_[np.full(len(coarse), D / 2), np.full(len(fines), d / 2)]
    edges = np.linspace(0, 4 * D, 5)
    col = SeepageColumn(edges, (2 * D) ** 2, head_bottom=0.0, head_top=0.03, rho_s=RHO_S)
    sol = col.update(pos, r)
    n, ss = col.bins.porosity, col.bins.specific_surface
    assert np.all((n > 0) & (n < 1 - np.pi / 6 + 1e-12))
    np.testing.assert_allclose(col.conductivity, kozeny_carman_conductivity(n, ss, RHO_S))
    np.testing.assert_allclose(
        sol.head, layered_column_head(edges, col.conductivity, 0, 0.03), atol=1e-13
    )
    # coarse-only cells: K from eq. 4.8 with S_s = 6 / (rho_s D)
    empty = SeepageColumn(edges, (2 * D) ** 2, 0.0, 0.03, rho_s=RHO_S)
    empty.update(coarse, np.full(len(coarse), D / 2))
    k0 = kozeny_carman_conductivity(1 - np.pi / 6, 6 / (RHO_S * D), RHO_S)
    np.testing.assert_allclose(empty.conductivity, k0, rtol=1e-12)
    np.testing.assert_allclose(empty.solution.head_gradient, 0.03 / (4 * D), rtol=1e-10)
    # CGM-V per cell: the drag on the whole spheres of a cell is −γ_w dh/dz V_cell (eq. 4.3)
    loc = col.local(pos)
    inside = np.isin(loc.cell, [0, 1, 2, 3])
    assert inside.all()
    f = FluidForces("cgm_v", flow=col, buoyancy=False)(pos, r, np.arange(len(pos)))
    assert np.all(f[:, :2] == 0) and np.all(f[:, 2] < 0)
    # skeleton only: every sphere lies wholly in its cell, so the drags of a cell add up to
    # −γ_w (dh/dz) V_cell exactly (eq. 4.3), whichever the weighting
    rc = np.full(len(coarse), D / 2)
    for law in ("cgm_v", "cgm_s"):
        fc = FluidForces(law, flow=empty, buoyancy=False)(coarse, rc, np.arange(len(coarse)))
        per_cell = np.bincount(empty.local(coarse).cell, weights=fc[:, 2], minlength=4)
        expect = -empty.solution.driving_gradient * (2 * D) ** 2 * D
        np.testing.assert_allclose(per_cell, expect, rtol=1e-12)
    # particles below the column feel no drag
    out = FluidForces("cgm_s", flow=col, buoyancy=False)(
        np.vstack([pos, [[D, D, -D]]]), np.r_[r, d / 2], [len(pos)]
    )
    np.testing.assert_array_equal(out, [[0.0, 0.0, 0.0]])


def test_mirror_and_periodic_images_continue_an_sc_lattice():
    from dragnet.coupling import MirrorImages, PeriodicImages

    D = 3e-3
    lat = sc_lattice(2, 2, 2, D)
    r = np.full(len(lat), D / 2)
    big = sc_lattice(6, 6, 2, D) - [2 * D, 2 * D, 0]
    for cls in (MirrorImages, PeriodicImages):
        p, ri, src = cls((0, 0), (2 * D, 2 * D), axes=(0, 1))(lat, r)
        assert len(p) == len(big) - len(lat) and np.all(ri == D / 2)
        allp = np.round(np.vstack([lat, p]) / D, 9)
        assert sorted(map(tuple, allp)) == sorted(map(tuple, np.round(big / D, 9)))
        np.testing.assert_allclose(lat[src, 2], p[:, 2])
    # with a margin only the spheres near a wall are imaged
    p, _, src = MirrorImages(0.0, 2 * D, axes=(0,), margin=0.6 * D)(lat, r)
    assert len(p) == len(lat)
    np.testing.assert_allclose(np.unique(p[:, 0]), [-0.5 * D, 2.5 * D])
    assert len(MirrorImages(0.0, 2 * D, axes=(0,), margin=0.4 * D)(lat, r)[0]) == 0


def test_network_law_with_images_equals_predict_drag_on_the_augmented_set():
    from dragnet.coupling import MirrorImages, UniformFlow
    from dragnet.dem_hook import predict_drag

    D, d = 3e-3, 0.3e-3
    coarse = sc_lattice(2, 2, 3, D)
    rng = np.random.default_rng(4)
    # fines at the pore centres (clear of the coarse spheres), jittered
    pores = (sc_lattice(1, 1, 2, D) + D / 2)[:, None, :] + rng.uniform(-0.1, 0.1, (2, 3, 3)) * D
    fines = np.vstack([pores.reshape(-1, 3), [[0.2 * D, D, 1.5 * D]]])  # one near a wall
    pos = np.vstack([coarse, fines])
    r = np.r_[np.full(len(coarse), D / 2), np.full(len(fines), d / 2)]
    dyn = np.arange(len(coarse), len(pos))[::-1]  # not in row order: rows picked by index
    flow = UniformFlow(driving_gradient=(0.0, 0.0, -2e3))
    images = MirrorImages((0.0, 0.0), (2 * D, 2 * D), axes=(0, 1), margin=1.5 * D)
    ff = FluidForces("network", flow=flow, images=images, buoyancy=False)
    f = ff(pos, r, dyn)
    p_img, r_img, _ = images(pos, r)
    p_all, r_all = np.vstack([pos, p_img]), np.r_[r, r_img]
    grad = np.broadcast_to(flow.driving_gradient, p_all.shape)
    ref = predict_drag(p_all, r_all, grad, targets=dyn)[dyn]
    assert f.shape == (len(dyn), 3) and len(p_img) > 0
    np.testing.assert_array_equal(f, ref)
    # the images matter: without them the fine next to the wall sees another box
    bare = FluidForces("network", flow=flow, buoyancy=False)(pos, r, dyn)
    assert not np.allclose(bare[0], f[0], rtol=1e-3)
    assert np.all(f[:, 2] > 0)  # along −(∇P − ρ_w g), the flow direction


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: FluidForces("cgm_s", rho_w=0.0), "rho_w = 0.0 must be > 0"),
        (lambda: FluidForces("cgm_s", mu=-1e-3), "mu = -0.001 must be > 0"),
        (lambda: FluidForces("cgm_s", force_scale=float("nan")), "force_scale = nan"),
        (lambda: FluidForces("cgm_s", gravity=(0, 0, float("inf"))), "gravity"),
        (lambda: FluidForces("cgm_s", gravity=(0, 0)), r"gravity must be 3 numbers .*\(0, 0\)"),
        (lambda: UniformFlow((0, 1)), r"driving_gradient must be 3 finite numbers in Pa/m"),
        (lambda: UniformFlow((0, 0, float("nan"))), r"driving_gradient .* nan"),
        (lambda: UniformFlow(fluid_velocity=(0, 0, float("inf"))), "fluid_velocity"),
        (lambda: bin_spheres([0.0, 1.0], 1.0, [0.0], [-1e-3], 2500.0), "row 0, -0.001"),
        (lambda: bin_spheres([0.0, 0.0], 1.0, [0.0], [1e-3], 2500.0), r"got \[0. 0.\]"),
    ],
)
def test_coupling_inputs_are_checked_with_the_value(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_a_non_finite_force_is_never_returned():
    pos = np.array([[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0]])
    r = np.full(2, 1e-4)

    def law(ctx):
        f = np.zeros((len(ctx.dynamic), 3))
        f[1, 2] = np.nan
        return f

    with pytest.raises(ValueError, match=r"non-finite force for 1 sphere\(s\); first: row 1"):
        FluidForces(law)(pos, r, [0, 1])
    # a flow provider without porosity: the CGM-V law says so before any force is made
    with pytest.raises(ValueError, match="no finite porosity for 2 particle"):
        FluidForces("cgm_v", flow=UniformFlow((0, 0, 1.0)))(pos, r, [0, 1])


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(rho_s=0.0), "rho_s = 0.0 must be > 0"),
        (dict(A=-2.0), "A = -2.0 must be > 0"),
        (dict(axis=3), "axis = 3 must be 0, 1 or 2"),
        (dict(cross_section=0.0), "cross_section = 0.0"),
    ],
)
def test_seepage_column_checks_its_parameters(kw, match):
    from dragnet.coupling import SeepageColumn

    args = dict(cross_section=1e-4, rho_s=2500.0) | kw
    with pytest.raises(ValueError, match=match):
        SeepageColumn([0.0, 0.01], args.pop("cross_section"), 0.0, 0.01, **args)
