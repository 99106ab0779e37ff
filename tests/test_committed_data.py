"""The committed datasets: schema, provenance, physics bounds, and completeness."""

import math
from pathlib import Path

import numpy as np
import pytest

from dragnet.dataset import COLUMNS, grid_cases, random_cases, read_dataset_csv, scan_records

DATA = Path(__file__).resolve().parent.parent / "data"
GRID = {c.case_id: c for c in grid_cases("all", clearance=2e-5)}


def _assert_name_denotes(name, mesh_params, packing):
    # (per packing: "production-v2" refined FCC only on 2026-12-17, its SC and BCC records
    # stood; "production" refined SC and BCC only, FCC records of production-v2 stand)
    from dragnet.dataset._sweep import _name_of
    from dragnet.unitcells import RESOLUTIONS

    assert name in RESOLUTIONS, f"resolution {name!r} of the data is not defined"
    assert _name_of(mesh_params, packing, prefer=name) == name, (
        f"{name!r} now means other {packing} settings"
    )


def _rows(name):
    path = DATA / name
    assert path.is_file(), f"{path} is not committed"
    with open(path, newline="") as f:
        header = f.readline().strip().split(",")
    assert header == list(COLUMNS)
    return read_dataset_csv(path)


@pytest.mark.parametrize(
    "name",
    [
        "table51.csv",
        "random_holdout.csv",
        "random_select.csv",
        # the former production settings' sets, kept for comparison
        "v2/table51.csv",
        "v2/random_holdout.csv",
        "v2/random_select.csv",
        "v1/table51.csv",
        "v1/random_holdout.csv",
        "v1/random_select.csv",
    ],
)
def test_committed_dataset_rows(name):
    if name == "random_select.csv" and not (DATA / name).is_file():
        pytest.skip(f"data/{name} is not committed yet")
    rows = _rows(name)
    assert rows, f"{name} is empty"
    ids = [r["case_id"] for r in rows]
    assert len(set(ids)) == len(ids)
    # one dataset, one resolution name, which still meshes every row's packing as the row
    # was meshed (a setting refined for one packing leaves the others' records standing,
    # with the former settings stored: one stored text per packing and epoch)
    assert len({r["resolution"] for r in rows}) == 1
    for key in sorted({(r["packing"], r["mesh_params"]) for r in rows}):
        _assert_name_denotes(rows[0]["resolution"], key[1], key[0])
    for r in rows:
        assert r["status"] == "ok", (r["case_id"], r["error"])
        assert r["mode"] == "cell"
        # the variational forces balance dP L^2 to solver tolerance plus the mismatch of the
        # meshed inlet and outlet sections (StokesResult.balance_error_faces, up to ~4e-5
        # where an edge on a cut circle was straightened; MUMPS solves exactly: residual
        # ~1e-15); the first 83 BCC cases were solved by MINRES at rtol 1e-10 in the
        # preconditioned norm. The surface integral carries the mesh's discretisation error
        # (0.7-1.3 %, README).
        assert r["balance_error_variational"] < 1e-4, r["case_id"]
        if "mumps" in r["solver"]:
            # block low-rank factors (the SC and BCC recompute from its 65th BCC hold-out case
            # on: "blr 1e-09") leave residuals ~2e-9 (benchmarks/results/mumps_blr.txt)
            blr = "blr 1e-09" in r["solver"]
            assert r["residual"] < (1e-8 if blr else 1e-12), r["case_id"]
        assert r["balance_error"] < 0.02, r["case_id"]
        # a few placements in the near-stagnant corners by the contacts (Moffatt eddies) feel
        # a tiny backward drag; both force estimates agree on it
        assert -1e-5 < r["fem_drag"] < 1 and math.isfinite(r["fem_fy"]), r["case_id"]
        if r["fem_drag"] <= 0:
            assert r["fem_drag_surface"] < 0, r["case_id"]
        assert r["fem_drag"] == pytest.approx(r["fem_fy"] / (r["dp"] * r["L"] ** 2), rel=1e-12)
        assert r["residual"] < 1e-8 and r["n_dofs"] > 0


def test_table51_cases_are_grid_cases():
    for r in _rows("table51.csv"):
        c = GRID[r["case_id"]]
        assert (r["packing"], r["d"], r["x"], r["y"], r["z"]) == pytest.approx(
            (c.packing, c.d, c.x, c.y, c.z)
        )


def test_holdout_is_off_grid_and_from_the_seeded_draw():
    rows = _rows("random_holdout.csv")
    want = set()
    for i, pk in enumerate(("SC", "BCC", "FCC")):
        want |= {c.case_id for c in random_cases(100, pk, seed=1 + i, clearance=2e-5)}
    ids = {r["case_id"] for r in rows}
    assert ids <= want and not ids & set(GRID)


def test_selection_set_is_off_grid_from_its_own_seeds_and_apart_from_the_holdout():
    # the set that chooses the default model among seeds (benchmarks/train_default.py
    # --select-on): random like the hold-out, but drawn from other seeds, never the hold-out
    if not (DATA / "random_select.csv").is_file():
        pytest.skip("data/random_select.csv is not committed yet")
    rows = _rows("random_select.csv")
    want = set()
    for i, pk in enumerate(("SC", "BCC", "FCC")):
        want |= {c.case_id for c in random_cases(50, pk, seed=11 + i, clearance=2e-5)}
    ids = {r["case_id"] for r in rows}
    holdout = {r["case_id"] for r in _rows("random_holdout.csv")}
    assert ids <= want and not ids & set(GRID) and not ids & holdout


def _n_rows(name):
    return len(_rows(name)) if (DATA / name).is_file() else 0


@pytest.mark.parametrize("version", ["", "v2/"])
def test_datasets_are_complete(version):
    # every valid Table 5.1 case of the three packings, the 300-case hold-out and the
    # 150-case selection set, at production and at production-v2
    n51, nho, nsel = (
        _n_rows(f"{version}{n}.csv") for n in ("table51", "random_holdout", "random_select")
    )
    assert n51 == len(GRID), f"{version}table51.csv holds {n51} of the {len(GRID)} grid cases"
    assert nho >= 300, f"{version}random_holdout.csv holds {nho} cases, fewer than 300"
    assert nsel >= 150, f"{version}random_select.csv holds {nsel} cases, fewer than 150"


@pytest.mark.fem
@pytest.mark.parametrize(
    ("folder", "case_id"),
    [
        ("table51", "BCC-d0.0001000-x0.0010000-y0.0010000-z0.0050000"),
        ("table51-v2", "BCC-d0.0001000-x0.0010000-y0.0010000-z0.0050000"),
        ("table51-v2", "SC-d0.0009000-x0.0055000-y0.0045000-z0.0055000"),
        ("table51-v3", "BCC-d0.0001000-x0.0010000-y0.0010000-z0.0050000"),  # on z = L/2
        ("table51-v3", "SC-d0.0009000-x0.0055000-y0.0045000-z0.0055000"),
        ("random_holdout-v2", "FCC-d0.0001856-x0.0019472-y0.0082115-z0.0033286"),
        ("mirror-check", "BCC-d0.0012000-x0.0010000-y0.0010000-z0.0050000"),  # on z = L/2
        ("mirror-check", "SC-d0.0014000-x0.0050000-y0.0035000-z0.0050000"),  # both planes
    ],
)
def test_the_mesh_of_a_committed_record_is_reproduced(folder, case_id):
    # a dataset is only consistent if every case is meshed alike: a change of a named mesh
    # setting (or of the size field) must come with a recompute, not slip in unnoticed
    import json

    from dragnet.unitcells import GridCase, UnitCell, mesh_cell

    path = DATA / "sweeps" / folder / "records" / f"{case_id}.json"
    if not path.is_file():
        pytest.skip(f"{path} is not committed")
    rec = json.loads(path.read_text())
    import gmsh

    # Another gmsh (Debian 13: 4.13) meshes the same setting differently: there the check
    # is looser, still far tighter than a changed setting moves (h_large x 0.5 on SC, the
    # last change, took the SC record from 45,560 to 103,468 cells)
    same_gmsh = gmsh.__version__ == json.loads(rec["versions"])["gmsh"]
    rel_cells, rel_volume = (5e-3, 5e-5) if same_gmsh else (0.1, 5e-4)
    _assert_name_denotes(rec["resolution"], rec["mesh_params"], rec["packing"])
    case = GridCase(case_id, rec["packing"], rec["d"], rec["x"], rec["y"], rec["z"])
    # a record solved on the part its mirror planes leave (record version 2) was meshed so
    mirror = tuple(a in rec.get("mirror", "none").replace("none", "") for a in "xz")
    cell = UnitCell(case.params(clearance=rec["clearance"]))
    cm = mesh_cell(cell, rec["resolution"], mirror=mirror)
    # Bit-identical on the machine and libraries that made the record (gmsh's volume against
    # dolfinx's quadrature: equal to ~1e-11). The same gmsh on another of these VMs (library
    # builds, CPU) moves a few tenths of a percent of the cells: on one the production-v1
    # BCC record's 22978 cells became 22974 (volume -1.2e-7, drag +0.04 %); on
    # 2026-12-18 (Xeon @ 2.00GHz with AVX-512) that record was exact again, while the
    # production BCC record below gave 16914 cells instead of 16963 (volume -1.3e-5, drag
    # +0.06 %). The check is for a changed setting or size field, which moves more.
    assert cm.stats.n_cells == pytest.approx(rec["n_cells"], rel=rel_cells)
    # (the reduced mesh holds 1/2 or 1/4 of the fluid; the record, the whole cell's)
    fluid = cm.stats.fluid_volume * 2 ** sum(mirror)
    assert fluid / rec["L"] ** 3 == pytest.approx(rec["porosity_mesh"], rel=rel_volume)


@pytest.mark.parametrize(
    ("version", "name", "surface_limit"),
    [("v2", "production-v2", None), ("v3", "production", 0.005)],
)
def test_the_recomputed_records_use_one_named_setting(version, name, surface_limit):
    # the recomputes (data/sweeps/*-v2 at the former production settings, consolidated into
    # data/v2/*.csv; *-v3 at the current ones, into data/*.csv): every record ok, at the one
    # setting its name denotes, with variational forces balanced to solver precision; at
    # production the surface integral meets the 0.5 % target too
    folders = sorted((DATA / "sweeps").glob(f"*-{version}"))
    if not folders:
        pytest.skip(f"no *-{version} dataset is committed")
    for folder in folders:
        good, bad = scan_records(folder)
        assert not bad, bad
        assert good, f"{folder} holds no records"
        for rec in good.values():
            cid = rec["case_id"]
            assert rec["status"] == "ok", (cid, rec["error"])
            assert rec["resolution"] == name, cid
            assert rec["balance_error_variational"] < 1e-4, cid
            _assert_name_denotes(name, rec["mesh_params"], rec["packing"])
            if surface_limit is not None:
                assert rec["balance_error"] <= surface_limit, (cid, rec["balance_error"])


def test_reflected_records_are_the_mirror_images_of_solved_records_of_their_folder():
    # `dragnet generate --reflect` (data/sweeps/table51-v3 from 2026-12-21 on): a record with
    # reflected_from is, field by field, reflect_record of a solved ok record of its folder
    from dragnet.dataset import reflect_record

    n = 0
    skip = {"started", "finished", "worker", "wall_time_s", "checksum", "record_version"}
    for folder in sorted((DATA / "sweeps").glob("*")):
        good, _ = scan_records(folder)
        for rec in good.values():
            src_id = rec.get("reflected_from")
            if not src_id:
                continue
            src = good.get(src_id)
            assert src is not None, f"{folder.name}/{rec['case_id']}: no record {src_id}"
            assert src["status"] == "ok" and not src.get("reflected_from"), src_id
            want = reflect_record(src, rec, rec["clearance"], rec.get("reflection"))
            diff = {k for k in set(want) | set(rec) if k not in skip and want.get(k) != rec.get(k)}
            assert not diff, (rec["case_id"], sorted(diff))
            n += 1
    if n == 0:
        pytest.skip("no reflected records are committed")


def test_surface_integral_balance_meets_the_half_percent_target():
    # the Stokes issue's target for the committed (production) solves; at production-v2 the
    # worst was 1.14 % (SC; data/v2/), converging ~O(h) with the large spheres' mesh
    # (README, benchmarks/results/surface_balance.txt)
    rows = [r for n in ("table51", "random_holdout", "random_select") for r in _rows(f"{n}.csv")]
    assert {r["resolution"] for r in rows} == {"production"}
    worst = max(r["balance_error"] for r in rows)
    assert worst <= 0.005, f"worst surface-integral balance error {worst:.4f}"


#: estimated discretisation error of ``production-v2`` drags, median and worst of the study
#: (benchmarks/results/convergence-production-current.md, scale 1.0)
_ERR_MEDIAN, _ERR_WORST = 0.0032, 0.0104


#: Floor [ΔP L²] on the transverse mismatch per map: it holds two solves' errors (twice one's
#: on a cell that is its own image, where the exact value is 0). Transverse forces have no
#: error estimate, so this is an empirical noise floor, set at ~2x the largest mismatch on
#: the committed grid: xz 9.8e-7, y 3.3e-6 (SC cells on y = L/2 by the contacts, drags 1e-5
#: to 5e-5 ΔP L², Fx 4-11 % of |F|), xz+y 1.4e-6. The test below shows that it still
#: rejects a wrong map.
_TRANSVERSE_FLOOR = {"xz": 2e-6, "y": 5e-6, "xz+y": 3e-6}
#: A wrong map per transform (no swap, no sign change, swap without the sign change)
_WRONG_MAP = {"xz": lambda f: f, "y": lambda f: f, "xz+y": lambda f: (f[2], f[1], f[0])}


@pytest.mark.parametrize("transform", ["xz", "y", "xz+y"])
def test_cells_related_by_a_symmetry_feel_the_same_forces(transform):
    # Swapping x and z maps a cell of each packing onto another cell (the skeleton and its
    # necks are symmetric, the flow runs along y, x and z faces carry the same condition), and
    # the Table 5.1 grid holds both cells of many such pairs; a cell on x = z maps onto itself.
    # Each is meshed on its own, so a pair differs by the part of the mesh error that changes
    # with the placement (a precision check: a bias shared by all cells cancels). Bounds: twice
    # the worst estimated error per pair and the median one over the pairs (drags); Fx of one
    # is Fz of the other within 5 % of |F| (transverse forces have no error estimate; the
    # BCC and FCC pairs reach 0.9 %, near-stagnant SC pairs more, within the floor;
    # benchmarks/swap_pairs.py), which a wrong reflection or sign
    # convention would exceed many times over. The same for the mirror image in y = L/2 with
    # the flow reversed (transform "y": Stokes flow is reversible; Fx and Fz change sign, and a
    # cell on y = L/2 is its own image, so there Fx = Fz = 0).
    from dragnet.dataset import map_force, swap_pairs

    # the v2 grid (production-v2): its cells were solved independently, most of v3 are images
    folder = DATA / "sweeps" / "table51-v2"
    if not folder.is_dir():
        pytest.skip("no recomputed grid is committed")
    good, _ = scan_records(folder)
    ok = [r for r in good.values() if r["status"] == "ok"]
    # independent solves only
    pairs = swap_pairs(ok, include_self=True, reflected=False, transform=transform)
    two = [(a, b) for a, b in pairs if a is not b]
    assert len(two) >= 100, f"only {len(two)} {transform} pairs in {folder}"
    # near-stagnant placements (the Moffatt-eddy corners by the necks, |drag| ~ 1e-6 ΔP L²)
    # carry an absolute error of that order: a floor of 1e-6 ΔP L² on the drags, and
    # _TRANSVERSE_FLOOR on the transverse mismatch
    floor, floor_t = 1e-6, _TRANSVERSE_FLOOR[transform]

    def transverse_ok(a, b, mapping):
        size = math.hypot(a["fem_fx"], a["fem_fy"], a["fem_fz"])
        fx, _, fz = mapping((a["fem_fx"], a["fem_fy"], a["fem_fz"]))
        mismatch = max(abs(b["fem_fx"] - fx), abs(b["fem_fz"] - fz))
        return mismatch <= 0.05 * size + floor_t * a["dp"] * a["L"] ** 2

    # the bound discriminates: a wrong sign or swap breaks it on many pairs (here 58-75 %)
    wrong = sum(not transverse_ok(a, b, _WRONG_MAP[transform]) for a, b in two)
    assert wrong >= len(two) / 3, f"a wrong {transform} map fails only {wrong} of {len(two)}"
    for a, b in pairs:
        da, db = a["fem_drag"], b["fem_drag"]
        assert abs(da - db) <= 2 * _ERR_WORST * max(abs(da), abs(db)) + floor, (
            a["case_id"],
            da / db - 1,
        )
        size = math.hypot(a["fem_fx"], a["fem_fy"], a["fem_fz"])
        fx, _, fz = map_force((a["fem_fx"], a["fem_fy"], a["fem_fz"]), transform)
        mismatch = max(abs(b["fem_fx"] - fx), abs(b["fem_fz"] - fz))
        assert mismatch <= 0.05 * size + floor_t * a["dp"] * a["L"] ** 2, (
            a["case_id"],
            b["case_id"],
            mismatch / size,
        )
    rel = [abs(a["fem_drag"] / b["fem_drag"] - 1) for a, b in two if abs(a["fem_drag"]) > 1e-4]
    assert np.median(rel) <= _ERR_MEDIAN, np.median(rel)
