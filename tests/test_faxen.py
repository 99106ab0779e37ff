"""Faxén baseline: the shipped skeleton-flow fields and the law against FEM."""

import numpy as np
import pytest

from dragnet._compat import trapezoid
from dragnet.faxen import SkeletonField, faxen_drag, load_field
from dragnet.unitcells import skeleton_porosity

PACKINGS = ("SC", "BCC", "FCC")


@pytest.mark.parametrize("packing", PACKINGS)
def test_field_mean_velocity_is_darcy_velocity(packing):
    # the cell average of u (zero in the solid) is the superficial velocity q/L^2 = k dP/(mu L)
    f = load_field(packing)
    ax = np.linspace(0.0, f.L, f.n)
    mean = trapezoid(trapezoid(trapezoid(f.u_hat[..., 1], ax), ax), ax) / f.L**3
    assert mean == pytest.approx(f.provenance["permeability"] / f.L, rel=1e-2)
    # the fluid nodes sample the pore space (trapezoid weights: face nodes count half)
    frac = trapezoid(trapezoid(trapezoid(f.fluid.astype(float), ax), ax), ax) / f.L**3
    assert frac == pytest.approx(skeleton_porosity(packing), abs=0.02)


@pytest.mark.parametrize("packing", PACKINGS)
def test_field_mirror_symmetry(packing):
    # x -> L - x is a symmetry of every cell and of the flow along y: u_y even, u_x odd
    # (to mesh error: the unstructured mesh is not mirror symmetric; worst near the walls)
    f = load_field(packing)
    both = f.fluid & f.fluid[::-1]
    scale = np.abs(f.u_hat[..., 1]).max()
    even = np.abs(f.u_hat[..., 1] - f.u_hat[::-1, :, :, 1])[both]
    odd = np.abs(f.u_hat[..., 0] + f.u_hat[::-1, :, :, 0])[both]
    assert np.median(even) < 0.02 * scale and np.median(odd) < 0.02 * scale
    # a wrongly oriented field (flow along x) would fail both


def test_save_load_roundtrip_and_corrupt(tmp_path):
    f = load_field("BCC")
    p = tmp_path / "BCC.npz"
    f.save(p)
    g = SkeletonField.load(p)
    assert g.packing == "BCC" and g.n == f.n
    np.testing.assert_array_equal(g.u_hat, f.u_hat.astype(np.float32).astype(float))
    p.write_bytes(p.read_bytes()[:1000])
    with pytest.raises(ValueError, match="BCC.npz"):
        SkeletonField.load(p)


def test_faxen_scaling_and_errors():
    c = np.array([[0.005, 0.005, 0.005], [0.002, 0.004, 0.005]])
    a = faxen_drag("SC", 2e-4, c)
    b = faxen_drag("SC", 4e-4, 2 * c, L=0.02)  # similar cell twice the size
    np.testing.assert_allclose(a, b, rtol=1e-12)
    assert np.all(a > 0)
    with pytest.raises(ValueError, match="positive"):
        faxen_drag("SC", -1e-4, c)
    with pytest.raises(ValueError, match="outside the cell"):
        faxen_drag("SC", 1e-4, [0.02, 0.005, 0.005])


@pytest.mark.fem
def test_faxen_is_the_small_sphere_limit_of_fem():
    # in the open pore of SC the FEM drag exceeds Faxén's by the walls' reflection of the
    # sphere's disturbance, which is first order in d: the relative gap shrinks ~linearly
    from dragnet.stokes import solve
    from dragnet.unitcells import CellParams, SmallSphere

    c = (0.005, 0.005, 0.005)
    gaps = []
    for d in (1e-4, 3e-4):
        fem = solve(CellParams("SC", small=SmallSphere(d, c)), "coarse").small_drag_normalized
        gaps.append(1 - faxen_drag("SC", d, c)[0] / fem)
    assert 0 < gaps[0] < 0.07
    assert 0.2 < gaps[0] / gaps[1] < 0.5  # ~1/3 for a first-order effect


def test_a_given_field_must_be_of_the_packing_asked():
    sc = load_field("SC")
    with pytest.raises(ValueError, match="the given field is of SC, not of the packing 'FCC'"):
        faxen_drag("FCC", 1e-4, [[0.005, 0.005, 0.005]], field=sc)
    # the cached field is shared by every call: it cannot be written into
    with pytest.raises(ValueError, match="read-only"):
        sc.u_hat[0, 0, 0, 1] = 1.0


def test_packing_aliases_still_work():
    c = [[0.005, 0.005, 0.005]]
    assert faxen_drag("fcc", 1e-4, c) == faxen_drag("FCC", 1e-4, c)
    assert faxen_drag("fcc", 1e-4, c, field=load_field("FCC")) == faxen_drag("FCC", 1e-4, c)
