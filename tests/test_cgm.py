import math

import numpy as np
import pytest

from dragnet.cgm import (
    cgm_s_drag,
    cgm_s_share,
    cgm_v_drag,
    cgm_v_share,
    darcy_total_drag,
    darcy_velocity,
    kozeny_carman_conductivity,
    permeability_from_conductivity,
    specific_surface,
    specific_surface_binary,
)
from dragnet.unitcells import UnitCell

L, DP = 0.01, 1.0


@pytest.mark.parametrize(
    "packing, d, c",
    [("SC", 1e-3, (0.005,) * 3), ("BCC", 5e-4, (0.005, 0.001, 0.001)), ("FCC", 3e-4, (0.005,) * 3)],
)
def test_shares_sum_to_one_and_closed_forms(packing, d, c):
    cell = UnitCell.from_params(packing, d=d, center=c)
    v = np.array(list(cell.particle_volumes().values()))
    a = np.array(list(cell.particle_areas().values()))
    sv, ss = cgm_v_share(v), cgm_s_share(a)
    assert sv.sum() == pytest.approx(1, abs=1e-15) and ss.sum() == pytest.approx(1, abs=1e-15)
    nsolid = {"SC": 8, "BCC": 2, "FCC": 4}[packing]
    R = cell.design_radius
    assert sv[-1] == pytest.approx(d**3 / (d**3 + nsolid * (2 * R) ** 3), rel=1e-13)
    assert ss[-1] == pytest.approx(d**2 / (d**2 + nsolid * (2 * R) ** 2), rel=1e-13)
    # eq. 5.9: F = (ΔP/L) V_i / (1 − n) with n the cell porosity -> F / (ΔP L²) = share
    n = cell.porosity(design=True)
    f = cgm_v_drag(-DP / L, v[-1], n) / (DP * L**2)
    assert f == pytest.approx(sv[-1], rel=1e-13)
    # eq. 5.12 with S_s = ΣA / (ρ_s ΣV) gives the surface share
    rho_s = 2650.0
    s_s = specific_surface(a, v, rho_s)
    f = cgm_s_drag(-DP / L, a[-1], n, s_s, rho_s) / (DP * L**2)
    assert f == pytest.approx(ss[-1], rel=1e-13)


def test_vector_drags_and_shapes():
    gp = np.array([[0.0, -100.0, 0.0], [0.0, -50.0, 0.0]])
    f = cgm_v_drag(gp, np.array([1e-9, 2e-9]), np.array([0.4, 0.4]))
    np.testing.assert_allclose(f[:, 1], [100 * 1e-9 / 0.6, 50 * 2e-9 / 0.6])
    assert f.shape == (2, 3)
    shares = cgm_v_share(np.array([[1.0, 3.0], [2.0, 2.0]]))
    np.testing.assert_allclose(shares, [[0.25, 0.75], [0.5, 0.5]])


def test_scalar_or_vector_gradient_whatever_the_number_of_particles():
    vol, n = np.array([1.0, 2.0, 3.0]), 0.5
    g = np.array([-1.0, -2.0, -3.0])
    # three scalars, one per particle
    np.testing.assert_allclose(cgm_v_drag(g, vol, n, vector=False), [2.0, 8.0, 18.0])
    # one vector for the three particles: (3, 3), row i = −g V_i / (1 − n)
    f = cgm_v_drag(g, vol, n, vector=True)
    assert f.shape == (3, 3)
    np.testing.assert_allclose(f, -np.outer(vol, g) / (1 - n))
    # unambiguous shapes are inferred: one vector for 2 or 4 particles, a vector per particle
    assert cgm_v_drag(g, vol[:2], n).shape == (2, 3)
    assert cgm_v_drag(g, np.ones(4), n).shape == (4, 3)
    assert cgm_v_drag(np.tile(g, (3, 1)), vol, n).shape == (3, 3)
    assert cgm_v_drag(g, 1.0, n).shape == (3,)
    v = np.array([[0.0, 1e-3, 0.0]] * 3)
    assert darcy_total_drag(v, [1.0, 2.0, 3.0], 1e-3).shape == (3, 3)


def test_per_rev_porosity_as_a_column_gives_each_rev_its_own():
    n = np.array([0.2, 0.5, 0.8])
    F = cgm_v_drag(-1.0, np.ones((3, 3)), n[:, None])
    np.testing.assert_allclose(F, np.repeat(1.0 / (1.0 - n)[:, None], 3, axis=1), rtol=1e-15)


def test_darcy_total_drag_is_pressure_drop_times_area():
    K, dh = 1e-3, 0.5  # head drop over a 1 cm column of section 1 cm²
    i = dh / L
    v = darcy_velocity(K, -i)
    F = darcy_total_drag(v, L**3, K)
    # the drag on the particles balances the pressure drop: γ_w Δh A
    assert F == pytest.approx(9810 * dh * L**2, rel=1e-12)


def test_kozeny_carman_reproduces_thesis_value():
    # Chapter 3: K = 0.00134 m/s for the fine layer (n = 0.37, d = 0.346 mm, ρ_s = 2500)
    d, rho_s, n = 0.346e-3, 2500.0, 0.37
    s_s = 6 / (rho_s * d)
    K = kozeny_carman_conductivity(n, s_s, rho_s, A=10**0.5)
    assert K == pytest.approx(1.34e-3, rel=0.01)
    # default: classical Kozeny–Carman, k = n³ d² / (180 (1 − n)²) for spheres
    k = permeability_from_conductivity(kozeny_carman_conductivity(n, s_s, rho_s))
    assert k == pytest.approx(n**3 * d**2 / (180 * (1 - n) ** 2), rel=1e-12)


def test_specific_surface_binary_matches_direct_sum():
    R, r, rho = 1.5e-3, 0.15e-3, 2500.0
    nL, nf, V = 10, 3000, 1e-6
    vL, vf = 4 / 3 * math.pi * R**3 * nL, 4 / 3 * math.pi * r**3 * nf
    aL, af = 4 * math.pi * R**2 * nL, 4 * math.pi * r**2 * nf
    n = 1 - (vL + vf) / V
    direct = specific_surface([aL, af], [vL, vf], rho)
    assert specific_surface_binary(n, vL / V, R, r, rho) == pytest.approx(direct, rel=1e-12)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: cgm_v_share([1.0, -1.0]), "finite and >= 0"),
        (lambda: cgm_v_share([0.0, 0.0]), "sum to zero"),
        (lambda: cgm_v_drag(1.0, 1.0, 1.2), r"porosity must be in \[0, 1\)"),
        (lambda: kozeny_carman_conductivity(0.4, 0.0, 2500.0), "specific_surface"),
        (lambda: darcy_total_drag(1.0, 1.0, 0.0), "conductivity must be finite and > 0"),
        (lambda: kozeny_carman_conductivity(0.3, 10.0, rho_s=0.0), "rho_s=0.0 must be finite"),
        (lambda: cgm_s_drag(-1.0, 1e-6, 0.4, 0.0, 2500.0), "specific_surface must be finite"),
        (lambda: cgm_s_drag(-1.0, 1e-6, 0.4, 10.0, -1.0), "rho_s=-1.0 must be finite and > 0"),
        (lambda: cgm_v_drag(-1.0, -1e-9, 0.4), "volume must be finite and >= 0"),
        (lambda: specific_surface_binary(0.4, 0.3, 0.0, 1e-4, 2500.0), "R=0.0 must be"),
        # three particles and three values: one vector or three scalars? must be said
        (lambda: cgm_v_drag([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0], 0.4), "pass vector=True"),
        (lambda: cgm_v_drag([-1.0, -2.0], [1.0, 2.0], 0.4, vector=True), "last axis of 3"),
        (lambda: kozeny_carman_conductivity(0.4, 10.0, 2500.0, A=-1.0), "A = -1.0 must be > 0"),
        (lambda: kozeny_carman_conductivity(0.0, 10.0, 2500.0), r"in \(0, 1\).*got 0.0"),
        # one porosity per REV for (M, N) volumes is (M, 1): a (M,) one is named, not mixed in
        (
            lambda: cgm_v_drag(-1.0, np.ones((3, 4)), [0.2, 0.5, 0.8]),
            r"volume \(3, 4\), porosity \(3,\) do not broadcast.*\(M, 1\)",
        ),
        (
            lambda: cgm_s_drag(-1.0, np.ones((2, 5)), 0.4, [10.0, 20.0], 2500.0),
            r"area \(2, 5\), porosity \(\), specific_surface \(2,\) do not broadcast",
        ),
    ],
)
def test_bad_inputs(call, match):
    with pytest.raises(ValueError, match=match):
        call()
