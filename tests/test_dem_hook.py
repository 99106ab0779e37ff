import dataclasses
import logging
import math
import subprocess
import sys
import zlib

import numpy as np
import pytest
from scipy.integrate import quad

from dragnet.dem_hook import (
    BOX_FACTORS,
    FEATURE_NAMES,
    DragInfo,
    bounding_volumes,
    default_model,
    flow_frame,
    predict_drag,
    small_mask,
    sphere_box_area,
    sphere_box_volume,
    sphere_box_volume_area,
)
from dragnet.unitcells import UnitCell

L = 0.01
ALL_FEATURES = FEATURE_NAMES + ("porosity_skeleton",)
# Table 5.1 grid points: ties (SC centre, BCC/FCC symmetric planes), points near faces and
# spheres, and generic ones
CASES = [
    ("SC", 1e-3, (0.005, 0.005, 0.005)),
    ("SC", 1e-4, (0.0065, 0.0045, 0.006)),
    ("SC", 3.6e-3, (0.005, 0.005, 0.005)),
    ("SC", 2e-3, (0.0075, 0.005, 0.005)),
    ("BCC", 1e-3, (0.005, 0.001, 0.001)),
    ("BCC", 3e-4, (0.002, 0.006, 0.001)),
    ("BCC", 1.1e-3, (0.001, 0.001, 0.005)),
    ("BCC", 4e-4, (0.005, 0.009, 0.001)),
    ("FCC", 5e-4, (0.005, 0.005, 0.005)),
    ("FCC", 1e-4, (0.001, 0.006, 0.001)),
    ("FCC", 9e-4, (0.003, 0.002, 0.002)),
    ("FCC", 4e-4, (0.004, 0.007, 0.003)),
    ("FCC", 1.1e-3, (0.005, 0.009, 0.001)),
]


def lattice_assembly(cell):
    """The lattice spheres around the cell (UnitCell's own list and order) + the small one."""
    lat = cell._lattice(cell.design_radius)
    x = np.array([c for _, c in lat] + [cell.small.center])
    r = np.r_[np.full(len(lat), cell.design_radius), cell.small.radius]
    return x, r, len(r) - 1


class LinearModel:
    """Test double of dragnet.ann.DragModel: same attributes, a linear predict."""

    feature_names = FEATURE_NAMES
    length_scale = L

    def __init__(self, lo=None, hi=None, weights=None):
        n = len(self.feature_names)
        self.input_min = np.full(n, -1.0) if lo is None else np.asarray(lo, dtype=float)
        self.input_max = np.full(n, 1.0) if hi is None else np.asarray(hi, dtype=float)
        self.w = np.linspace(0.1, 0.7, n) if weights is None else np.asarray(weights)
        self.calls = []

    def predict(self, X):
        X = np.asarray(X, dtype=float)
        self.calls.append(X.copy())
        return 0.01 + X @ self.w


def cell_vector(cell, names=FEATURE_NAMES):
    f = cell.features()
    return np.array([f[n] for n in names])


# ------------------------------------------------------------------ geometry: references
def _chord(x, rho, y0, y1):
    s = math.sqrt(max(rho * rho - x * x, 0.0))
    return max(0.0, min(y1, s) - max(y0, -s))


def _disc_rect(rho, x0, x1, y0, y1):
    a, b = max(x0, -rho), min(x1, rho)
    if b <= a:
        return 0.0
    pts = [p for y in (y0, y1) for p in (math.sqrt(max(rho**2 - y * y, 0)),) for p in (p, -p)]
    pts = [p for p in pts if a < p < b]
    return quad(_chord, a, b, args=(rho, y0, y1), points=pts or None, epsabs=1e-15, limit=200)[0]


def _arc(rho, x0, x1, y0, y1):
    """Angle of the circle of radius rho (centre 0) inside the rectangle."""
    ang = [0.0, 2 * math.pi]
    for x in (x0, x1):
        if abs(x) < rho:
            t = math.acos(x / rho)
            ang += [t, 2 * math.pi - t]
    for y in (y0, y1):
        if abs(y) < rho:
            t = math.asin(y / rho)
            ang += [t % (2 * math.pi), (math.pi - t) % (2 * math.pi)]
    ang = sorted(ang)
    tot = 0.0
    for u, v in zip(ang[:-1], ang[1:], strict=True):
        m = 0.5 * (u + v)
        if x0 < rho * math.cos(m) < x1 and y0 < rho * math.sin(m) < y1:
            tot += v - u
    return tot


def quad_reference(c, r, lo, hi):
    """Volume: ∫ dz (disc ∩ rectangle); area (Archimedes): r ∫ dz (arc angle), with breakpoints."""
    lo, hi = np.asarray(lo) - c, np.asarray(hi) - c
    z0, z1 = max(lo[2], -r), min(hi[2], r)
    if z1 <= z0:
        return 0.0, 0.0
    pts = []
    for x in (lo[0], hi[0], 0.0):
        for y in (lo[1], hi[1], 0.0):
            for q in (x * x, y * y, x * x + y * y):
                if q < r * r:
                    pts += [math.sqrt(r * r - q), -math.sqrt(r * r - q)]
    pts = [p for p in pts if z0 < p < z1] or None

    def rho(z):
        return math.sqrt(max(r * r - z * z, 0.0))

    def fv(z):
        return _disc_rect(rho(z), lo[0], hi[0], lo[1], hi[1])

    def fa(z):
        return r * _arc(rho(z), lo[0], hi[0], lo[1], hi[1])

    v = quad(fv, z0, z1, points=pts, epsabs=1e-16, epsrel=1e-12, limit=200)[0]
    a = quad(fa, z0, z1, points=pts, epsabs=1e-16, epsrel=1e-12, limit=200)[0]
    return v, a


# ------------------------------------------------------------------ geometry tests
def test_geometry_analytic_cases():
    r = 0.7
    V, A = 4 / 3 * math.pi * r**3, 4 * math.pi * r**2
    c = np.array([0.1, -0.2, 0.3])
    big = 10.0
    cases = [
        # (lower, upper) relative to the centre, expected volume and area fractions
        ((-1, -1, -1), (1, 1, 1), V, A),  # fully inside
        ((-big, -big, 0), (big, big, big), V / 2, A / 2),  # half
        ((0, 0, 0), (big, big, big), V / 8, A / 8),  # octant
        ((0, 0, -big), (big, big, big), V / 4, A / 4),  # quarter
        ((2 * r, -1, -1), (3 * r, 1, 1), 0.0, 0.0),  # fully outside
        ((0.8 * r, 0.8 * r, -1), (2, 2, 1), 0.0, 0.0),  # box corner beyond the sphere
    ]
    for t in (0.0, 0.25 * r, 0.9 * r, -0.5 * r):  # caps beyond the plane z = t
        h = r - t
        cases.append(
            (
                (-big, -big, t),
                (big, big, big),
                math.pi * h * h * (3 * r - h) / 3,
                2 * math.pi * r * h,
            )
        )
    lo = np.array([cc[0] for cc in cases], dtype=float) + c
    hi = np.array([cc[1] for cc in cases], dtype=float) + c
    v, a = sphere_box_volume_area(c, r, lo, hi)
    np.testing.assert_allclose(v, [cc[2] for cc in cases], rtol=1e-13, atol=1e-15 * V)
    np.testing.assert_allclose(a, [cc[3] for cc in cases], rtol=1e-13, atol=1e-15 * A)
    np.testing.assert_allclose(sphere_box_volume(c, r, lo, hi), v, rtol=0, atol=0)
    np.testing.assert_allclose(sphere_box_area(c, r, lo, hi), a, rtol=0, atol=0)


def test_box_inside_the_sphere_is_exact():
    v, a = sphere_box_volume_area([0.0, 0.0, 0.0], 1.0, [-0.5] * 3, [0.5] * 3)
    assert v == 1.0 and a == 0.0
    # an off-centre box touching the sphere from inside: still the box, no surface
    h = 1 / math.sqrt(3) * (1 - 1e-9)  # farthest corner just inside: the special case
    v, a = sphere_box_volume_area([0.0, 0.0, 0.0], 1.0, [-h] * 3, [h] * 3)
    assert v == pytest.approx((2 * h) ** 3, rel=1e-15) and a == 0.0


def test_geometry_matches_quadrature_to_1e10():
    rng = np.random.default_rng(1)
    for _ in range(6):
        c = rng.uniform(-1, 1, 3)
        r = rng.uniform(0.3, 1.2)
        lo = rng.uniform(-1.2, 0.3, 3)
        hi = lo + rng.uniform(0.1, 1.5, 3)  # includes spheres wider than the box
        v, a = sphere_box_volume_area(c, r, lo, hi)
        vr, ar = quad_reference(c, r, lo, hi)
        assert abs(v - vr) <= 1e-10 * r**3 and abs(a - ar) <= 1e-10 * r**2


def test_geometry_matches_monte_carlo():
    rng = np.random.default_rng(2)
    n = 200_000
    for _ in range(6):
        c = rng.uniform(-0.5, 0.5, 3)
        r = rng.uniform(0.4, 1.0)
        lo = rng.uniform(-1.0, 0.2, 3)
        hi = lo + rng.uniform(0.3, 1.5, 3)
        v, a = sphere_box_volume_area(c, r, lo, hi)
        # volume: uniform points in the sphere's bounding cube
        p = c + rng.uniform(-r, r, (n, 3))
        hit_s = np.sum((p - c) ** 2, axis=1) < r * r
        inside = hit_s & np.all((p > lo) & (p < hi), axis=1)
        frac = inside.mean()
        sv = math.sqrt(frac * (1 - frac) / n) * (2 * r) ** 3
        assert abs(v - frac * (2 * r) ** 3) < 5 * sv + 1e-12
        # area: uniform points on the sphere
        d = rng.normal(size=(n, 3))
        s = c + r * d / np.linalg.norm(d, axis=1)[:, None]
        fa = np.all((s > lo) & (s < hi), axis=1).mean()
        sa = math.sqrt(fa * (1 - fa) / n) * 4 * math.pi * r**2
        assert abs(a - fa * 4 * math.pi * r**2) < 5 * sa + 1e-12


def test_geometry_symmetries_and_scaling():
    rng = np.random.default_rng(3)
    c = rng.uniform(-0.3, 0.3, (50, 3))
    r = rng.uniform(0.2, 1.0, 50)
    lo = rng.uniform(-1.0, 0.0, (50, 3))
    hi = lo + rng.uniform(0.2, 1.6, (50, 3))
    v, a = sphere_box_volume_area(c, r, lo, hi)
    perm = [2, 0, 1]
    vp, ap = sphere_box_volume_area(c[:, perm], r, lo[:, perm], hi[:, perm])
    vm, am = sphere_box_volume_area(-c, r, -hi, -lo)  # point reflection
    vs, as_ = sphere_box_volume_area(3 * c + 1, 3 * r, 3 * lo + 1, 3 * hi + 1)
    for x, y in ((vp, v), (vm, v), (vs, 27 * v), (ap, a), (am, a), (as_, 9 * a)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14)
    # the 8 octants around any point partition the sphere
    p = rng.uniform(-0.5, 0.5, 3)
    big = 5.0
    los = [[p[k] if (o >> k) & 1 else -big for k in range(3)] for o in range(8)]
    his = [[big if (o >> k) & 1 else p[k] for k in range(3)] for o in range(8)]
    vo, ao = sphere_box_volume_area(np.zeros(3), 0.9, los, his)
    assert vo.sum() == pytest.approx(4 / 3 * math.pi * 0.9**3, rel=1e-13)
    assert ao.sum() == pytest.approx(4 * math.pi * 0.9**2, rel=1e-13)


def test_centred_box_fast_path_matches_general_on_degenerate_cases():
    from dragnet.dem_hook._geometry import _cut_centred_unit

    # centres on faces, edges and corners of the box, tangent spheres, exact 0 and 1 distances
    vals = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 0.3, 1.7])
    hh = np.array([1.0, 1.5, 2.0])
    u = np.array(np.meshgrid(vals, vals, vals, hh, indexing="ij")).reshape(4, -1)
    ax, ay, az, h = u
    touching = np.maximum(np.maximum(ax, ay), az) < h + 1.0
    ax, ay, az, h = ax[touching], ay[touching], az[touching], h[touching]
    v, a = _cut_centred_unit(ax, ay, az, h)
    c = np.stack([ax, ay, az], axis=1)
    vr, ar = sphere_box_volume_area(c, 1.0, -h[:, None] * np.ones(3), h[:, None] * np.ones(3))
    np.testing.assert_allclose(v, vr, rtol=0, atol=1e-14)
    np.testing.assert_allclose(a, ar, rtol=0, atol=1e-13)
    assert np.all(v >= -1e-15) and np.all(v <= 4 / 3 * math.pi + 1e-14)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(radii=-1.0), "radii"),
        (dict(radii=0.0), "radii"),
        (dict(radii=np.nan), "radii"),
        (dict(centers=(0, np.inf, 0)), "centers"),
        (dict(centers=(0, 0)), "centers"),
        (dict(upper=(-1, 1, 1)), "upper"),
    ],
)
def test_geometry_bad_inputs(kw, match):
    args = dict(centers=(0, 0, 0), radii=1.0, lower=(0, 0, 0), upper=(1, 1, 1)) | kw
    with pytest.raises(ValueError, match=match):
        sphere_box_volume_area(**args)


# ------------------------------------------------------------------ bounding volumes
@pytest.mark.parametrize("packing, d, c", CASES)
def test_bounding_volume_equals_unit_cell(packing, d, c):
    """In an infinite lattice any box of side L holds the cell's solid: features are equal."""
    cell = UnitCell.from_params(packing, d=d, center=c)
    x, r, i = lattice_assembly(cell)
    bv = bounding_volumes(x, r, small=[i], box_size=packing)
    assert bv.box_size[0] == pytest.approx(L, rel=1e-14)  # the packing rule gives L
    f, g = cell.features(), bv.features()
    for name in ALL_FEATURES:
        assert g[name][0] == pytest.approx(f[name], rel=1e-9, abs=1e-12 * L), name
    # the same nearest sphere as UnitCell (ties: first in its lattice list = lowest index)
    _, off = cell.nearest_large()
    np.testing.assert_allclose(bv.offset[0], off, rtol=0, atol=1e-12 * L)


@pytest.mark.parametrize("packing, d, c", CASES[::2])
def test_bounding_volume_frame_scale_and_order_invariance(packing, d, c):
    """Rotated (flow frame), scaled and shuffled assembly: same inputs; ties only swap spheres."""
    cell = UnitCell.from_params(packing, d=d, center=c)
    x, r, i = lattice_assembly(cell)
    rng = np.random.default_rng(zlib.crc32(repr((packing, d, c)).encode()))
    u = rng.normal(size=3)  # flow direction in the DEM frame
    Q = flow_frame(u).T  # maps +y onto u, the inverse of the flow frame
    perm = rng.permutation(len(r))
    scale, shift = 3.0, np.array([1.0, -2.0, 0.5])
    xs = (x @ Q.T * scale + shift)[perm]
    rs = r[perm] * scale
    inew = int(np.flatnonzero(perm == i)[0])
    bv = bounding_volumes(xs, rs, u, small=[inew], box_size=packing, length_scale=L)
    assert bv.box_size[0] == pytest.approx(scale * L, rel=1e-13)
    f, g = cell.features(), bv.features()
    for name in ("cgm_v", "cgm_s", "d_over_D", "porosity", "porosity_skeleton"):
        assert g[name][0] == pytest.approx(f[name], rel=1e-9), name
    got = np.array([g["dx"][0], g["dy"][0], g["dz"][0]])
    centres = np.array([cc for _, cc in cell._lattice(cell.design_radius)])
    dist = np.linalg.norm(np.asarray(c) - centres, axis=1)
    tied = np.asarray(c) - centres[dist <= dist.min() + 1e-12 * L]
    assert np.min(np.abs(tied - got).max(axis=1)) < 1e-11 * L


def test_bounding_volume_sums_equal_brute_force():
    """Neighbour search + fast paths vs the direct measure over every particle."""
    rng = np.random.default_rng(4)
    n = 400
    x = rng.uniform(0, 0.03, (n, 3))
    x[n // 2 :] += (5.0, 0.0, 3.0)  # a second cluster far away: sparse, looked-up columns
    r = np.where(rng.random(n) < 0.3, rng.uniform(2e-3, 4e-3, n), rng.uniform(1e-4, 8e-4, n))
    large = r >= 0.5 * r.max()
    for box_size, flow in (
        ("BCC", (0.0, 1.0, 0.0)),
        (4e-3, (1.0, 1.0, 0.0)),  # boxes narrower than the large spheres: general path
        ("SC", rng.normal(size=(n, 3))),  # a flow direction per particle: rotated boxes
    ):
        bv = bounding_volumes(x, r, flow, box_size=box_size)
        assert len(bv) == int((~large).sum()) > 50
        for k in rng.choice(len(bv), 25, replace=False):
            i = bv.index[k]
            R = bv.rotation[k]
            q = (x - x[i]) @ R.T
            h = 0.5 * bv.box_size[k]
            v, a = sphere_box_volume_area(q, r, -h * np.ones(3), h * np.ones(3))
            assert bv.solid_volume[k] == pytest.approx(v.sum(), rel=1e-12)
            assert bv.solid_area[k] == pytest.approx(a.sum(), rel=1e-12)
            assert bv.skeleton_volume[k] == pytest.approx(v[large].sum(), rel=1e-12, abs=1e-30)
            assert bv.own_volume[k] == pytest.approx(v[i], rel=1e-13)
            gaps = np.linalg.norm(x[large] - x[i], axis=1) - r[large]
            j = np.flatnonzero(large)[np.argmin(gaps)]
            assert bv.nearest[k] == j
            np.testing.assert_allclose(bv.offset[k], R @ (x[i] - x[j]), atol=1e-15)
            assert bv.d_over_D[k] == pytest.approx(r[i] / r[j], rel=1e-14)


def test_nearest_large_uses_surface_gap_and_lowest_index_on_ties():
    x = np.array([[0, 0, 0], [3e-3, 0, 0], [-3e-3, 0, 0], [0, 2.5e-3, 0.0]])
    r = np.array([2e-4, 2.5e-3, 2.5e-3, 1e-3])
    # particle 3 has the closest centre (2.5 mm) but its gap (1.5 mm) exceeds 0.5 mm;
    # 1 and 2 are tied: the lower index wins
    bv = bounding_volumes(x, r, small=[0], box_size=0.01)
    assert bv.nearest[0] == 1
    np.testing.assert_allclose(bv.offset[0], [-3e-3, 0, 0])
    bv = bounding_volumes(x[[0, 2, 1, 3]], r[[0, 2, 1, 3]], small=[0], box_size=0.01)
    assert bv.nearest[0] == 1 and bv.offset[0][0] == pytest.approx(3e-3)


def test_box_rule_and_small_mask():
    assert BOX_FACTORS["SC"] == 2.0
    for p in ("SC", "BCC", "FCC"):
        cell = UnitCell.from_params(p)
        assert BOX_FACTORS[p] * cell.D == pytest.approx(cell.L, rel=1e-15)
    r = np.array([1.0, 0.49, 0.5, 0.2])
    np.testing.assert_array_equal(small_mask(r), [False, True, False, True])
    np.testing.assert_array_equal(small_mask(r, small_threshold=0.3), [False, False, False, True])
    np.testing.assert_array_equal(small_mask(r, small=[0]), [True, False, False, False])
    with pytest.raises(ValueError, match="small_threshold"):
        small_mask(r, small_threshold=1.5)


def test_flow_frame():
    rng = np.random.default_rng(5)
    u = np.vstack([rng.normal(size=(20, 3)), [[0, 1, 0], [0, -1, 0], [1e-9, -1, 0], [0, 0, 2]]])
    R = flow_frame(u)
    un = u / np.linalg.norm(u, axis=1)[:, None]
    np.testing.assert_allclose(
        np.einsum("pab,pb->pa", R, un), np.tile([0, 1, 0], (len(u), 1)), atol=1e-14
    )
    np.testing.assert_allclose(
        R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (len(u), 1, 1)), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    np.testing.assert_allclose(R[20], np.eye(3), atol=0)
    np.testing.assert_allclose(R[21], np.diag([-1.0, -1.0, 1.0]), atol=0)
    np.testing.assert_allclose(R[23] @ [1, 0, 0], [1, 0, 0], atol=1e-15)  # z -> y about x


# ------------------------------------------------------------------ predict_drag
def test_predict_drag_is_network_times_box_drag_along_minus_gradient():
    cell = UnitCell.from_params("SC", d=1e-3, center=(0.006, 0.0045, 0.0055))
    x, r, i = lattice_assembly(cell)
    model = LinearModel()
    expected = float(model.predict(cell_vector(cell)[None])[0])
    for grad in ((0.0, -250.0, 0.0), (30.0, 0.0, -40.0)):
        g = np.asarray(grad)
        Q = flow_frame(-g).T  # the cell's +y onto the flow direction −∇p
        F, info = predict_drag(x @ Q.T, r, g, model=model, box_size="SC", return_info=True)
        gn = np.linalg.norm(g)
        np.testing.assert_allclose(F[i], expected * gn * L**3 * (-g / gn), rtol=1e-9)
        np.testing.assert_allclose(model.calls[-1][0], cell_vector(cell), rtol=1e-9, atol=1e-15)
        assert info.n_small == 1 and info.n_network == 1 and info.n_out_of_range == 0
        assert info.n_large == len(r) - 1 and info.policy == "cgm_s"


def test_large_particles_get_cgm_s_of_their_box():
    cell = UnitCell.from_params("SC")  # skeleton only: 216 lattice spheres
    lat = cell._lattice(cell.design_radius)
    x = np.array([c for _, c in lat])
    r = np.full(len(x), cell.design_radius)
    g = np.array([0.0, 0.0, -80.0])
    F = predict_drag(x, r, g, model=LinearModel(), box_size="SC")
    inner = np.all((x > 0) & (x < L), axis=1)  # their boxes lie inside the lattice
    # a box of side L holds the solid of one cell: 8 spheres' surface, so F = |∇p| L³ / 8
    np.testing.assert_allclose(F[inner], np.tile([0, 0, 80.0 * L**3 / 8], (8, 1)), rtol=1e-12)
    # with a small sphere, its box total is the cell's: shares add up like CGM-S
    small = UnitCell.from_params("SC", d=1e-3, center=(0.005, 0.005, 0.005))
    xs, rs, i = lattice_assembly(small)
    model = LinearModel(lo=np.full(7, 5.0), hi=np.full(7, 6.0))  # everything out of range
    Fs, info = predict_drag(xs, rs, g, model=model, return_info=True)
    assert info.n_out_of_range == 1 and not model.calls
    assert Fs[i, 2] == pytest.approx(small.features()["cgm_s"] * 80.0 * L**3, rel=1e-12)


def test_large_particles_in_boxes_smaller_than_themselves():
    # two large spheres (R = 2.5 mm, 4.2 mm apart along x): a 3 or 4 mm box holds only part of
    # the own sphere; its CGM-S share is that part of the own surface over all surface in it
    R, g, a = 2.5e-3, np.array([0.0, -10.0, 0.0]), 4.2e-3
    x = np.array([[0.0, 0.0, 0.0], [a, 0.0, 0.0]])
    r = np.full(2, R)
    F = predict_drag(x, r, g, model=LinearModel(), box_size=3e-3)
    h = 1.5e-3
    own = sphere_box_area([0, 0, 0], R, [-h] * 3, [h] * 3)
    other = sphere_box_area([a, 0, 0], R, [-h] * 3, [h] * 3)
    assert other == 0 and own > 0  # the neighbour does not reach into the box
    np.testing.assert_allclose(F[:, 1], 10.0 * (3e-3) ** 3, rtol=1e-12)  # share 1, along +y
    bigger = predict_drag(x, r, g, model=LinearModel(), box_size=4e-3)
    own4 = sphere_box_area([0, 0, 0], R, [-2e-3] * 3, [2e-3] * 3)
    oth4 = sphere_box_area([a, 0, 0], R, [-2e-3] * 3, [2e-3] * 3)
    assert oth4 > 0
    np.testing.assert_allclose(bigger[0, 1], own4 / (own4 + oth4) * 10.0 * 4e-3**3, rtol=1e-12)
    assert np.all(bigger[:, 1] <= 10.0 * 4e-3**3)
    # a box wholly inside its sphere has no surface: the CGM-S drag is undefined
    with pytest.raises(ValueError, match="box of particle 0 .* lies inside a sphere"):
        predict_drag(x, r, g, model=LinearModel(), box_size=1e-3)


def test_flow_frame_near_minus_y_and_extreme_gradients():
    for u in ([1e-158, -1.0, 0.0], [0.0, -1.0, 1e-160], [1e200, 3e200, 0.0], [1e-170, 0, 2e-170]):
        R = flow_frame(u)
        assert np.all(np.isfinite(R))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
        v = np.asarray(u) / np.max(np.abs(u))
        np.testing.assert_allclose(R @ (v / np.linalg.norm(v)), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(flow_frame([1e-158, -1.0, 0.0]), np.diag([-1.0, -1, 1]), atol=1e-15)
    # predict_drag with such a gradient gives the exact +y-flow result
    cell = UnitCell.from_params("SC", d=1e-3, center=(0.005, 0.005, 0.005))
    x, r, i = lattice_assembly(cell)
    a = predict_drag(x, r, (-1e-160, 100.0, 0.0), model=LinearModel(), targets=[i])
    b = predict_drag(x, r, (0.0, 100.0, 0.0), model=LinearModel(), targets=[i])
    assert np.all(np.isfinite(a)) and a[i] == pytest.approx(b[i], rel=1e-14)


def test_non_finite_model_output_and_empty_selections():
    class NaNModel(LinearModel):
        def predict(self, X):
            return np.full(len(X), np.nan)

    cell = UnitCell.from_params("SC", d=1e-3, center=(0.005, 0.005, 0.005))
    x, r, i = lattice_assembly(cell)
    with pytest.raises(ValueError, match=f"non-finite drag \\(first: particle {i}\\)"):
        predict_drag(x, r, (0, -1.0, 0), model=NaNModel(), out_of_range="clip")
    # [] selects nothing (it is a float64 array): no force, no error
    F = predict_drag(x, r, (0, -1.0, 0), model=LinearModel(), targets=[])
    assert F.shape == (len(x), 3) and not F.any()
    assert not small_mask(r, small=[]).any()
    # a boolean mask as index means those particles, not the indices 0 and 1
    mask = np.zeros(len(x), dtype=bool)
    mask[[i, 3]] = True
    a = bounding_volumes(x, r, index=mask, small=[i])
    b = bounding_volumes(x, r, index=np.flatnonzero(mask), small=[i])
    np.testing.assert_array_equal(a.solid_volume, b.solid_volume)
    with pytest.raises(ValueError, match="index must be integer indices or a boolean mask"):
        bounding_volumes(x, r, index=[0.5], small=[i])


def test_raise_policy_ignores_particles_without_gradient():
    cell = UnitCell.from_params("SC", d=1e-3, center=(0.005, 0.005, 0.005))
    x, r, i = lattice_assembly(cell)
    model = LinearModel(lo=np.full(7, 5.0), hi=np.full(7, 6.0))  # everything out of range
    g = np.zeros((len(x), 3))
    F = predict_drag(x, r, g, model=model, out_of_range="raise")  # no gradient: no force
    assert not F.any()
    g[i] = (0, -1.0, 0)
    with pytest.raises(ValueError, match="out of the model's range"):
        predict_drag(x, r, g, model=model, out_of_range="raise")


def test_pressure_gradient_per_particle():
    cell = UnitCell.from_params("BCC", d=3e-4, center=(0.002, 0.006, 0.001))
    x, r, i = lattice_assembly(cell)
    model = LinearModel()
    far = np.array([1.0, 0.0, 0.0])  # a second copy, far away, with its own gradient
    X = np.vstack([x, x + far])
    Rr = np.r_[r, r]
    g1, g2 = np.array([0.0, -100.0, 0.0]), np.array([0.0, -300.0, 0.0])
    G = np.vstack([np.tile(g1, (len(x), 1)), np.tile(g2, (len(x), 1))])
    F = predict_drag(X, Rr, G, model=model, box_size="BCC")
    F1 = predict_drag(x, r, g1, model=model, box_size="BCC")
    np.testing.assert_allclose(F[: len(x)], F1, rtol=1e-12, atol=1e-30)
    np.testing.assert_allclose(F[len(x) :], 3 * F1, rtol=1e-12, atol=1e-30)
    # per-particle directions: rotated boxes; the small particle's own gradient counts
    G2 = G.copy()
    G2[len(x) :] = (0.0, 0.0, 200.0)
    F2 = predict_drag(X, Rr, G2, model=model, box_size="BCC")
    assert F2[len(x) + i, 2] < 0 and abs(F2[len(x) + i, :2]).max() == 0
    np.testing.assert_allclose(F2[i], F1[i], rtol=1e-12)
    # zero gradient: zero force
    G3 = G.copy()
    G3[:] = 0.0
    assert not np.any(predict_drag(X, Rr, G3, model=model))


def _porosity_out_of_range():
    """An FCC assembly whose small particle's porosity lies above a linear model's range."""
    cell = UnitCell.from_params("FCC", d=5e-4, center=(0.005, 0.005, 0.005))
    x, r, i = lattice_assembly(cell)
    f = cell_vector(cell)
    lo, hi = f - 1.0, f + 1.0
    k = FEATURE_NAMES.index("porosity")
    hi[k] = f[k] - 0.05
    return cell, x, r, i, f, lo, hi, k


def test_out_of_range_policies():
    cell, x, r, i, f, lo, hi, k = _porosity_out_of_range()
    g = (0.0, -10.0, 0.0)
    gn = 10.0
    model = LinearModel(lo, hi)
    F, info = predict_drag(x, r, g, model=model, box_size="FCC", return_info=True)
    assert F[i, 1] == pytest.approx(cell.features()["cgm_s"] * gn * L**3, rel=1e-12)
    assert info.n_out_of_range == 1 and info.n_network == 0 and not model.calls
    assert info.out_of_range["porosity"] == 1 and sum(info.out_of_range.values()) == 1
    F, info = predict_drag(
        x, r, g, model=model, box_size="FCC", out_of_range="clip", return_info=True
    )
    clipped = f.copy()
    clipped[k] = hi[k]
    assert F[i, 1] == pytest.approx(float(model.predict(clipped[None])[0]) * gn * L**3, rel=1e-9)
    assert info.n_out_of_range == 1 and info.n_network == 1 and info.policy == "clip"
    with pytest.raises(ValueError, match=r"porosity.*outside the training range"):
        predict_drag(x, r, g, model=model, box_size="FCC", out_of_range="raise")
    # within the tolerance: not out of range
    hi[k] = f[k] - 1e-4 * (hi[k] - lo[k])
    F, info = predict_drag(
        x, r, g, model=LinearModel(lo, hi), box_size="FCC", out_of_range="raise", return_info=True
    )
    assert info.n_out_of_range == 0 and info.n_network == 1


def test_particles_without_gradient_are_not_counted_or_checked():
    # out-of-range counts, the "raise" policy and the box-surface check concern particles
    # that get a force; a zero gradient gives none whatever the box holds
    _, x, r, i, _, lo, hi, _ = _porosity_out_of_range()
    X, R = np.vstack([x, x + (1.0, 0, 0)]), np.r_[r, r]
    G = np.zeros((len(X), 3))
    G[len(x) :] = (0.0, -10.0, 0.0)  # only the far copy is driven
    model = LinearModel(lo, hi)
    F, info = predict_drag(X, R, G, model=model, box_size="FCC", return_info=True)
    assert info.n_out_of_range == 1 and info.out_of_range["porosity"] == 1
    assert not F[: len(x)].any() and F[len(x) + i, 1] > 0
    with pytest.raises(ValueError, match=r"^1 small particle\(s\) out of the model's range"):
        predict_drag(X, R, G, model=model, box_size="FCC", out_of_range="raise")
    G[:] = 0.0  # nothing driven: nothing out of range, nothing to refuse
    F, info = predict_drag(
        X, R, G, model=model, box_size="FCC", out_of_range="raise", return_info=True
    )
    assert info.n_out_of_range == 0 and info.n_network == 0 and not F.any()
    # a box inside a large sphere has no CGM-S, which matters only with a gradient
    assert not predict_drag(X, R, G, model=model, box_size=1e-3).any()
    with pytest.raises(ValueError, match="lies inside a sphere"):
        predict_drag(X, R, (0, -1.0, 0), model=model, box_size=1e-3)


def test_small_and_targets_take_masks_or_indices_only():
    cell = UnitCell.from_params("SC", d=1e-3, center=(0.006, 0.0045, 0.0055))
    x, r, i = lattice_assembly(cell)
    model = LinearModel()
    mask = r < 0.5 * r.max()
    ref = predict_drag(x, r, (0, -5.0, 0), model=model, small=mask)
    np.testing.assert_array_equal(
        predict_drag(x, r, (0, -5.0, 0), model=model, small=np.flatnonzero(mask)), ref
    )
    for key in ("small", "targets"):
        # a 0/1 integer mask would pick particles 0 and 1 as indices
        with pytest.raises(ValueError, match=f"{key} holds {len(r)} integers, all 0 or 1"):
            predict_drag(x, r, (0, -5.0, 0), model=model, **{key: mask.astype(int)})
        with pytest.raises(ValueError, match=rf"{key} indices must be in \[0, {len(r)}\)"):
            predict_drag(x, r, (0, -5.0, 0), model=model, **{key: [-1]})
        with pytest.raises(ValueError, match=f"{key} must be a boolean mask or 1-D integer"):
            predict_drag(x, r, (0, -5.0, 0), model=model, **{key: [0.5]})


def test_small_without_large_particle():
    x = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    r = np.array([1e-4, 2e-4])
    F, info = predict_drag(x, r, (0, -1.0, 0), model=LinearModel(), small=[0, 1], return_info=True)
    assert info.n_no_large == 2 and info.n_network == 0 and info.n_large == 0
    assert info.n_out_of_range == 2 and not any(info.out_of_range.values())
    # each is alone in its box (side 2 d): CGM-S share 1, F = |∇p| L³
    np.testing.assert_allclose(F[:, 1], 1.0 * (4 * r) ** 3, rtol=1e-12)
    with pytest.raises(ValueError, match="no large particle"):
        predict_drag(x, r, (0, -1.0, 0), model=LinearModel(), small=[0, 1], out_of_range="raise")


def test_targets_drag_info_and_logging(caplog):
    cell = UnitCell.from_params("SC", d=1e-3, center=(0.006, 0.0045, 0.0055))
    x, r, i = lattice_assembly(cell)
    model = LinearModel()
    full = predict_drag(x, r, (0, -5.0, 0), model=model)
    with caplog.at_level(logging.DEBUG, logger="dragnet.dem_hook._predict"):
        part, info = predict_drag(x, r, (0, -5.0, 0), model=model, targets=[i, 3], return_info=True)
    assert "predict_drag" in caplog.text and "DragInfo" in caplog.text
    np.testing.assert_allclose(part[[i, 3]], full[[i, 3]], rtol=1e-14)
    assert not np.delete(part, [i, 3], axis=0).any()
    assert (info.n_small, info.n_large, info.n_particles) == (1, 1, len(r))
    with pytest.raises(dataclasses.FrozenInstanceError):
        info.n_small = 3
    assert isinstance(info, DragInfo) and set(info.timings) >= {"features", "network", "total"}


def test_default_model_is_loaded_once(monkeypatch):
    import dragnet.ann

    loads = []

    def fake_load(path=None):
        loads.append(path)
        return LinearModel()

    monkeypatch.setattr(dragnet.ann, "load_model", fake_load)
    default_model.cache_clear()
    try:
        cell = UnitCell.from_params("SC", d=1e-3, center=(0.006, 0.0045, 0.0055))
        x, r, _ = lattice_assembly(cell)
        predict_drag(x, r, (0, -1.0, 0))
        predict_drag(x, r, (0, -1.0, 0))
        assert loads == [None]
    finally:
        default_model.cache_clear()


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(positions=np.full((3, 3), np.nan)), r"positions\[0, 0\]"),
        (dict(radii=np.array([1e-3, -1e-4, 1e-3])), r"radii\[1\] = -0.0001.*> 0"),
        (dict(radii=np.array([1e-3, 0.0, 1e-3])), r"radii\[1\]"),
        (dict(radii=np.array([1e-3, np.inf, 1e-3])), r"radii\[1\]"),
        (dict(radii=np.ones(4) * 1e-3), r"radii must have shape \(N,\) = \(3,\)"),
        (dict(positions=np.zeros((3, 2))), r"positions must have shape \(N, 3\)"),
        (dict(pressure_gradient=np.zeros((4, 3))), r"pressure_gradient must have shape"),
        (dict(pressure_gradient=(0, np.nan, 0)), r"pressure_gradient\[1\] = nan"),
        (dict(out_of_range="ignore"), "out_of_range"),
        (dict(box_size="HCP"), "box_size"),
        (dict(box_size=-1.0), "box_size"),
        (dict(small_threshold=0.0), "small_threshold"),
        (dict(range_tol=-1.0), "range_tol"),
        (dict(targets=[5]), "targets"),
    ],
)
def test_predict_drag_bad_inputs(kw, match):
    args = (
        dict(
            positions=np.array([[0, 0, 0], [0.004, 0, 0], [0.0, 0.004, 0]], dtype=float),
            radii=np.array([2e-3, 2e-4, 2e-3]),
            pressure_gradient=(0, -1.0, 0),
            model=LinearModel(),
        )
        | kw
    )
    with pytest.raises(ValueError, match=match):
        predict_drag(**args)


def test_import_does_not_pull_heavy_modules():
    code = (
        "import sys, dragnet.dem_hook as d; d.predict_drag; "
        "print(sorted(m for m in ('yade', 'torch', 'dolfinx', 'gmsh', 'dragnet.dem_hook.yade') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_matrix_columns_are_the_named_features():
    # matrix() computes only the requested columns; they must be those of features()
    from dragnet.dem_hook._features import _FEATURES

    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 0.02, (300, 3))
    r = np.where(np.arange(300) < 40, 2.5e-3, rng.uniform(2e-4, 6e-4, 300))
    bv = bounding_volumes(x, r, (0.3, -1.0, 0.2))
    feats = bv.features()
    assert set(feats) == set(_FEATURES)
    names = list(feats)[::-1]
    X = bv.matrix(names)
    for k, nm in enumerate(names):
        np.testing.assert_array_equal(X[:, k], feats[nm])
    with pytest.raises(ValueError, match="cannot be computed"):
        bv.matrix(["cgm_v", "tortuosity"])


def test_one_gradient_vector_equals_the_same_gradient_per_particle():
    # the (3,) fast path must give exactly the forces of that gradient repeated per particle
    rng = np.random.default_rng(8)
    x = rng.uniform(0.0, 0.03, (400, 3))
    r = np.where(np.arange(400) < 60, 2.5e-3, rng.uniform(2e-4, 6e-4, 400))
    for _ in range(5):
        g = rng.normal(size=3) * 10 ** rng.uniform(-2, 4)
        a = predict_drag(x, r, g)
        b = predict_drag(x, r, np.tile(g, (len(x), 1)))
        np.testing.assert_array_equal(a, b)


def test_network_rows_on_threads_agree_with_one_thread():
    # predict_drag runs a DragModel on the kernel's threads for many rows (whole chunks each)
    from dragnet.dem_hook._predict import _ROWS_PER_THREAD, _predict_rows

    m = default_model()
    rng = np.random.default_rng(6)
    n = 3 * _ROWS_PER_THREAD + 123
    X = m.input_min + rng.uniform(size=(n, len(m.feature_names))) * (m.input_max - m.input_min)
    one = _predict_rows(m, X, 1)
    for t in (2, 3):
        np.testing.assert_allclose(_predict_rows(m, X, t), one, rtol=1e-13, atol=0)
    np.testing.assert_allclose(one, m.predict(X), rtol=1e-13, atol=0)
