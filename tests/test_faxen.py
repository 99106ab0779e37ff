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
def test_field_has_the_symmetries_of_the_cell(packing):
    # the 16 maps of the cell problem (x and z mirrors, x <-> z, y mirror with the flow
    # reversed) leave the shipped (averaged) field unchanged; the FEM sample it averages was
    # symmetric to the mesh error already: u_y within 2 % (median), grad p within 10 %
    from dragnet.faxen._field import _images, asymmetry

    f = load_field(packing)
    for a in (f.u_hat, f.lap_hat):
        scale = np.abs(a).max()
        for im in _images(a):
            np.testing.assert_allclose(im, a, rtol=0, atol=1e-6 * scale)
    assert f.provenance["asymmetry_u_y"] < 0.02
    assert f.provenance["asymmetry_lap_y"] < 0.1
    # the measure sees a wrongly oriented field (the flow along x): many times less symmetric
    along_x = np.swapaxes(f.u_hat[..., 1], 0, 1)
    wrong = asymmetry(along_x, np.swapaxes(f.fluid, 0, 1))
    assert wrong > 0.03 and wrong > 10 * f.provenance["asymmetry_u_y"]
    # image cells get the same Faxén drag: (x, y, z) -> (z, y, x) and (x, L - y, z), at a
    # point in the fluid of all three packings (a point in the solid gave 0 everywhere)
    c = np.array([[0.0053, 0.0006, 0.0011], [0.0011, 0.0006, 0.0053], [0.0053, 0.0094, 0.0011]])
    fx = faxen_drag(packing, 2e-4, c)
    assert fx[0] > 0
    assert fx[0] == pytest.approx(fx[1], rel=1e-6) and fx[0] == pytest.approx(fx[2], rel=1e-6)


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
    with pytest.raises(ValueError, match=r"not in the fluid of the SC cell.*\[0.02, 0.005"):
        faxen_drag("SC", 1e-4, [0.02, 0.005, 0.005])
    # a centre in a large sphere (it interpolated to 0), or a sphere into one, is refused
    with pytest.raises(ValueError, match=r"1 sphere\(s\) not in the fluid.*index 1"):
        faxen_drag("SC", 1e-4, [[0.005, 0.005, 0.005], [0.0025, 0.0025, 0.0025]])
    with pytest.raises(ValueError, match="not in the fluid"):
        faxen_drag("SC", 5e-3, [0.005, 0.005, 0.005])
    with pytest.raises(ValueError, match="L=0.0 must be a cell side"):
        faxen_drag("SC", 1e-4, c, L=0.0)
    with pytest.raises(ValueError, match=r"centers must have shape \(N, 3\)"):
        faxen_drag("SC", 1e-4, [[0.005, 0.005]])


def test_faxen_is_the_small_sphere_limit_of_fem():
    # in the open pore of SC the FEM drag exceeds Faxén's by the walls' reflection of the
    # sphere's disturbance, which is first order in d: the relative gap grows linearly from 0.
    # FEM at production (the committed grid; a coarse mesh's ~3 % error on d = 0.1 mm would
    # swamp the gap there)
    import csv
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "data" / "table51.csv"
    with open(path, newline="") as f:
        rows = {
            float(r["d"]): r
            for r in csv.DictReader(f)
            if r["packing"] == "SC" and (r["x"], r["y"], r["z"]) == ("0.005",) * 3
        }
    ds = [1e-4, 2e-4, 3e-4, 4e-4]
    c = (0.005, 0.005, 0.005)
    gaps = np.array([1 - faxen_drag("SC", d, c)[0] / float(rows[d]["fem_drag"]) for d in ds])
    assert 0 < gaps[0] < 0.07
    slope = gaps / np.array(ds)
    assert slope.max() / slope.min() < 1.1  # linear in d, through 0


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
