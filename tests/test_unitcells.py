import dataclasses
import math

import numpy as np
import pytest

from dragnet.unitcells import (
    CellParams,
    PlacementError,
    SmallSphere,
    UnitCell,
    skeleton_porosity,
    table51_cases,
    table51_counts,
    touching_radius,
)

L = 0.01


@pytest.mark.parametrize(
    "packing, R, n, nspheres, solid",
    [
        ("SC", L / 4, 1 - math.pi / 6, 8, 8),
        ("BCC", math.sqrt(3) * L / 4, 1 - math.sqrt(3) * math.pi / 8, 9, 2),
        ("FCC", L / math.sqrt(8), 1 - math.pi / (3 * math.sqrt(2)), 14, 4),
    ],
)
def test_packings_match_spec(packing, R, n, nspheres, solid):
    assert touching_radius(packing) == pytest.approx(R, rel=1e-15)
    assert skeleton_porosity(packing) == pytest.approx(n, rel=1e-15)
    cell = UnitCell(CellParams(packing))
    assert len(cell.large) == nspheres
    # whole spheres inside the cell: cut spheres count by the fraction inside
    assert sum(s.fraction for s in cell.large) == pytest.approx(solid)
    assert cell.porosity(include_small=False, design=True) == pytest.approx(n, rel=1e-13)
    # the neck treatment (default 0.15 R) adds a little solid: below 0.5 % of the porosity
    dn = cell.porosity(include_small=False, design=False) - n
    assert -0.005 * n < dn < 0


def test_study_porosities():
    # the study quotes 0.477, 0.319 and 0.259; the exact values (1 - π/6 = 0.4764,
    # 1 - √3π/8 = 0.3198, 1 - π/(3√2) = 0.2595) differ from them in the third decimal
    for p, ref in (("SC", 0.477), ("BCC", 0.319), ("CCP", 0.259)):
        assert skeleton_porosity(p) == pytest.approx(ref, abs=1e-3)


def test_small_sphere_porosity_and_ratio():
    c = UnitCell.from_params("SC", d=1e-3, center=(5e-3,) * 3)
    vs = math.pi / 6 * 1e-9
    assert c.porosity(design=True) == pytest.approx(1 - math.pi / 6 - vs / L**3, rel=1e-13)
    assert c.d_over_D == pytest.approx(1e-3 / 5e-3)
    name, off = c.nearest_large()
    # the centre of the SC cell is equidistant (L/4·√3) from all 8 spheres
    assert np.linalg.norm(off) == pytest.approx(math.sqrt(3) * L / 4)


def test_offsets_to_nearest_sphere():
    c = UnitCell.from_params("SC", d=1e-4, center=(0.006, 0.0045, 0.0055))
    name, off = c.nearest_large()
    assert name == "sc_101"  # centre (7.5, 2.5, 7.5) mm
    np.testing.assert_allclose(off, [-0.0015, 0.002, -0.002], atol=1e-15)
    f = c.features()
    assert (f["dx"], f["dy"], f["dz"]) == pytest.approx((-0.0015, 0.002, -0.002), abs=1e-15)


def test_skeleton_only_cell_is_valid():
    c = UnitCell(CellParams("BCC"))
    assert c.small is None and c.placement_violations() == []


def test_grid_counts_zero_clearance():
    counts = table51_counts(contact="none")
    # BCC and FCC match SPEC §1 exactly
    assert counts["BCC"] == 350 and counts["FCC"] == 439
    # SC: SPEC quotes 2101. Six SC placements touch a large sphere exactly (gap 0 to 1e-19 m,
    # e.g. d = 1 mm with offsets (2, 1, 2) mm: |offset| = 3 mm = R + r); touching is rejected,
    # giving 2100, and rounding decides the six elsewhere (2101 = 2100 + one of them).
    assert counts["SC"] == 2100
    from dragnet.unitcells import grid_axes

    ax = grid_axes("SC")
    D, X, Y, Z = (a.ravel() for a in np.meshgrid(ax["d"], ax["x"], ax["y"], ax["z"], indexing="ij"))
    skel = UnitCell(CellParams("SC", contact="none"))
    _, gaps = skel.gap_table(np.stack([X, Y, Z], axis=1), D / 2)["sphere"]
    touching = np.sum(np.abs(gaps.min(axis=1)) < 1e-12 * L)
    assert touching == 6


def test_grid_counts_with_clearance():
    # SPEC §1: a clearance of 0.02 mm from spheres leaves about 2769
    assert table51_counts(contact="none", clearance=2e-5)["total"] == 2769
    # the default necks (0.15 R) reach no grid placement; thicker ones remove FCC cases
    assert table51_counts(clearance=2e-5) == table51_counts(contact="none", clearance=2e-5)
    thick = table51_counts(clearance=2e-5, contact_size=0.25)
    assert thick["SC"] == 2042 and thick["BCC"] == 316 and thick["FCC"] < 411


def test_grid_cases_are_valid_cells():
    cases = table51_cases("BCC", clearance=2e-5)
    assert len({c.case_id for c in cases}) == len(cases)
    for case in cases[::37]:
        UnitCell(case.params(clearance=2e-5))  # does not raise


@pytest.mark.parametrize(
    "center, d, match",
    [
        ((0.0075, 0.0075, 0.0075), 1e-3, "overlaps large sphere 'sc_111'"),
        ((0.005, 0.0003, 0.005), 1e-3, "face 'inlet'"),
        ((0.005, 0.00998, 0.005), 1e-4, "face 'outlet'"),
        ((0.00004, 0.005, 0.005), 1e-4, "face 'x0'"),
        ((0.005, 0.005, 0.0112), 1e-4, "outside the cell"),
    ],
)
def test_rejection_rules(center, d, match):
    with pytest.raises(PlacementError, match=match):
        UnitCell.from_params("SC", d=d, center=center)


def test_rejection_names_gap_and_clearance():
    # centre of SC cell, d = 3.6 mm: gap to each sphere = L√3/4 − R − r = 0.0301 mm
    gap = math.sqrt(3) * L / 4 - L / 4 - 0.0018
    assert 3e-5 < gap < 3.02e-5
    UnitCell.from_params("SC", d=0.0036, center=(0.005,) * 3, clearance=2e-5)
    with pytest.raises(PlacementError, match=r"gap 3\.013e-05 m, must exceed clearance=4e-05"):
        UnitCell.from_params("SC", d=0.0036, center=(0.005,) * 3, clearance=4e-5)


def test_face_clearance_rule():
    UnitCell.from_params("BCC", d=1e-4, center=(0.005, 6e-5, 0.001))
    with pytest.raises(PlacementError, match="face 'inlet'.*face_clearance=2e-05"):
        UnitCell.from_params("BCC", d=1e-4, center=(0.005, 6e-5, 0.001), face_clearance=2e-5)
    # by default half the clearance: a face is a mirror plane, the image is twice as far
    p = CellParams("BCC", clearance=2e-5)
    assert p.face_clearance is None and p.face_gap_min == 1e-5
    assert dataclasses.replace(p, clearance=4e-5).face_gap_min == 2e-5  # the rule, not a value
    UnitCell.from_params("BCC", d=1e-4, center=(0.005, 6.1e-5, 0.001), clearance=2e-5)
    with pytest.raises(PlacementError, match="face 'inlet'.*face_clearance=1e-05"):
        UnitCell.from_params("BCC", d=1e-4, center=(0.005, 5.9e-5, 0.001), clearance=2e-5)
    UnitCell.from_params(
        "BCC", d=1e-4, center=(0.005, 5.9e-5, 0.001), clearance=2e-5, face_clearance=0.0
    )


@pytest.mark.parametrize("packing", ["SC", "BCC", "FCC"])
def test_nearest_and_overlapping_spheres_carry_in_cell_names(packing):
    names = {s.name for s in UnitCell(CellParams(packing)).large}
    rng = np.random.default_rng(3)
    for c in rng.uniform(0, L, (40, 3)):
        try:
            cell = UnitCell.from_params(packing, d=1e-4, center=tuple(c))
        except PlacementError as err:
            # an overlap names a physical group (a sphere of the cell), not an image
            if "overlaps large sphere" in str(err):
                assert str(err).split("'")[1] in names, str(err)
            continue
        assert cell.nearest_large()[0] in names
    # BCC: the corner sphere at (L, 0, 0) is corner_100, not the image corner_000(1, 0, 0)
    with pytest.raises(PlacementError, match="overlaps large sphere 'corner_100'"):
        UnitCell.from_params("BCC", d=1e-4, center=(0.0099, 0.0003, 0.0003))


def test_table51_grid_refuses_another_cell_side():
    with pytest.raises(ValueError, match="L=0.02: the Table 5.1 grid"):
        table51_cases("SC", L=0.02)


def test_geometry_arrays_are_read_only():
    cell = UnitCell.from_params("SC", d=1e-3, center=(0.005, 0.005, 0.005))
    with pytest.raises(ValueError, match="read-only"):
        cell.large[0].center[0] = 0.5
    with pytest.raises(ValueError, match="read-only"):
        cell.necks[0].axis[0] = 0.0


def test_build_refuses_point_contacts_without_necks():
    from dragnet.unitcells._gmsh import build

    # raised before gmsh is touched (no model needed)
    with pytest.raises(ValueError, match="touch or nearly touch.*contact='none'"):
        build(None, UnitCell(CellParams("SC", contact="none")))
    near = touching_radius("SC") * (1 - 1e-9)  # no necks (not touching) but a 5e-12 m gap
    with pytest.raises(ValueError, match="skeleton_radius below"):
        build(None, UnitCell(CellParams("SC", skeleton_radius=near)))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(packing="HCP"), "packing='HCP'"),
        (dict(packing="SC", L=-1.0), "L=-1.0"),
        (dict(packing="SC", L=float("nan")), "L=nan"),
        (dict(packing="SC", skeleton_radius=0.003), r"skeleton_radius=0.003.*\(0, 0.0025\]"),
        (dict(packing="SC", skeleton_radius=0.0), "skeleton_radius=0.0"),
        (dict(packing="SC", clearance=-1e-5), "clearance=-1e-05"),
        (dict(packing="SC", contact="glue"), "contact='glue'"),
        (dict(packing="SC", contact_size=0.9), r"contact_size=0.9.*\(0, 0.5\]"),
    ],
)
def test_bad_cell_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        CellParams(**kw)


@pytest.mark.parametrize(
    "d, center, match",
    [
        (-1e-3, (0.005,) * 3, "diameter=-0.001"),
        (0.0, (0.005,) * 3, "diameter=0.0"),
        (float("nan"), (0.005,) * 3, "diameter=nan"),
        (1e-3, (0.005, float("nan"), 0.005), "y=nan"),
        (1e-3, (0.005, 0.005), "3 coordinates"),
    ],
)
def test_bad_small_sphere(d, center, match):
    with pytest.raises(ValueError, match=match):
        SmallSphere(d, center)


def test_smaller_skeleton_has_no_contacts():
    c = UnitCell(CellParams("SC", skeleton_radius=0.0018))
    assert c.necks == ()
    chi = 8 * 4 / 3 * math.pi * 0.0018**3 / L**3
    assert 1 - c.porosity(include_small=False) == pytest.approx(chi, rel=1e-13)


def test_cut_areas_sc_bcc_fcc():
    # BCC: 4 quarter-disks of corner spheres on each of inlet/outlet
    c = UnitCell(CellParams("BCC", skeleton_radius=0.004))
    assert sum(c.cut_areas("inlet").values()) == pytest.approx(math.pi * 0.004**2)
    # FCC without necks: 4 quarter disks + 1 full face disk
    c = UnitCell(CellParams("FCC", contact="shrink", contact_size=0.01))
    R = c.large[0].radius
    assert sum(c.cut_areas("outlet").values()) == pytest.approx(2 * math.pi * R**2)
