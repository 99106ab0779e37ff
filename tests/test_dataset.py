"""``dragnet generate`` and :mod:`dragnet.dataset`: sources, records, resume, faults, MPI, CSV.

The solves use the coarse mesh and two BCC cells with d = 1–1.2 mm (a few seconds each).
"""

import contextlib
import csv
import json
import logging
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dragnet.dataset import (
    COLUMNS,
    SCHEMA,
    RecordError,
    Sweep,
    SweepLocked,
    consolidate,
    random_cases,
    read_cases_csv,
    read_dataset_csv,
    read_record,
    schema_markdown,
    swap_pairs,
    sweep_lock,
    write_cases_csv,
    write_record,
)
from dragnet.unitcells import TABLE51, CellParams, GridCase, UnitCell, case_id

ROOT = Path(__file__).resolve().parents[1]
RES = "coarse"
CLEARANCE = 2e-5


def _case(packing, d, x, y, z):
    return GridCase(case_id(packing, d, x, y, z), packing, d, x, y, z)


GOOD = [
    _case("BCC", 0.0012, 0.001, 0.001, 0.005),
    _case("BCC", 0.001, 0.005, 0.008, 0.001),
]
#: overlaps the body-centre sphere: fails when its cell is built
BAD = _case("BCC", 0.003, 0.005, 0.005, 0.005)
#: values that depend on nothing but the case and the settings
PHYSICS = [c for c in COLUMNS if c not in ("wall_time_s", "started", "finished", "worker")]


def dragnet_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("dragnet")
    if exe.is_file() and os.access(exe, os.X_OK):
        return [str(exe)]
    return [sys.executable, "-m", "dragnet"]


def _env():
    return dict(os.environ, OMP_NUM_THREADS="1")


def run_cli(*args, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(
        dragnet_cmd() + ["generate", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_env(),
    )


def cases_csv(path: Path, cases) -> Path:
    write_cases_csv(cases, path)
    return path


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """Two good cases and one bad case, two local workers; consolidated."""
    out = tmp_path_factory.mktemp("sweep") / "ds"
    t0 = time.perf_counter()
    summary = Sweep(
        out, [*GOOD, BAD], resolution=RES, workers=2, clearance=CLEARANCE, progress=False
    ).run()
    elapsed = time.perf_counter() - t0
    cons = consolidate(out, out / "dataset.csv")
    return out, summary, cons, elapsed


def _records(out: Path) -> dict:
    return {p.stem: read_record(p) for p in sorted((out / "records").glob("*.json"))}


# --- case sources (no meshing) -------------------------------------------------------------
def test_random_cases_are_valid_reproducible_and_in_range():
    cases = random_cases(40, "BCC", seed=7, clearance=CLEARANCE)
    assert len(cases) == 40 and len({c.case_id for c in cases}) == 40
    assert random_cases(10, "BCC", seed=7, clearance=CLEARANCE) == cases[:10]  # prefix-stable
    assert random_cases(10, "BCC", seed=8, clearance=CLEARANCE) != cases[:10]
    spec = TABLE51["BCC"]
    for c in cases:
        for k in "dxyz":
            assert spec[k][0] <= getattr(c, k) <= spec[k][2]
        assert c.case_id == case_id("BCC", c.d, c.x, c.y, c.z)
        cell = UnitCell(CellParams("BCC", clearance=CLEARANCE, small=c.params().small))
        assert cell.placement_violations() == []


def test_cases_csv_roundtrip_and_errors(tmp_path):
    p = cases_csv(tmp_path / "c.csv", [*GOOD, BAD, GOOD[0]])
    assert read_cases_csv(p) == [*GOOD, BAD]  # repeats dropped, order kept
    (tmp_path / "named.csv").write_text(
        "packing,d,x,y,z,case_id\nccp,1e-3,1e-3,1e-3,4e-3,mine\nSC,1e-3,5e-3,5e-3,5e-3,\n"
    )
    a, b = read_cases_csv(tmp_path / "named.csv")
    assert (a.case_id, a.packing) == ("mine", "FCC")
    assert b.case_id == case_id("SC", 1e-3, 5e-3, 5e-3, 5e-3)
    (tmp_path / "bad.csv").write_text("packing,d,x,y\nSC,1,2,3\n")
    with pytest.raises(ValueError, match="missing column"):
        read_cases_csv(tmp_path / "bad.csv")
    (tmp_path / "bad2.csv").write_text("packing,d,x,y,z\nSC,1e-3,5e-3,abc,5e-3\n")
    with pytest.raises(ValueError, match="line 2"):
        read_cases_csv(tmp_path / "bad2.csv")
    (tmp_path / "bad3.csv").write_text("packing,d,x,y,z,case_id\nSC,1e-3,5e-3,5e-3,5e-3,a/b\n")
    with pytest.raises(ValueError, match="case_id"):
        read_cases_csv(tmp_path / "bad3.csv")


def test_cases_csv_spreadsheet_quirks(tmp_path):
    # a byte-order mark and trailing commas (spreadsheet exports) are accepted
    (tmp_path / "bom.csv").write_text(
        "\ufeffpacking,d,x,y,z\nSC,1e-3,5e-3,5e-3,5e-3,\n", encoding="utf-8"
    )
    (c,) = read_cases_csv(tmp_path / "bom.csv")
    assert (c.packing, c.d, c.y) == ("SC", 1e-3, 5e-3)
    # values beyond the header are refused, naming the physical line (after a blank one)
    (tmp_path / "extra.csv").write_text("packing,d,x,y,z\n\nSC,1e-3,5e-3,5e-3,5e-3,7\n")
    with pytest.raises(ValueError, match=r"line 3: 1 value\(s\) beyond the 5 header columns"):
        read_cases_csv(tmp_path / "extra.csv")
    # a value that is not a number names its column
    (tmp_path / "nan.csv").write_text("packing,d,x,y,z\n\nSC,1e-3,5e-3,abc,5e-3\n")
    with pytest.raises(ValueError, match=r"line 3: y='abc' is not a number"):
        read_cases_csv(tmp_path / "nan.csv")


def test_dataset_import_is_light():
    code = (
        "import sys, dragnet.dataset, dragnet.dataset._worker; "
        "print(','.join(m for m in ('numpy', 'mpi4py', 'petsc4py', 'dolfinx', 'gmsh') "
        "if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


def test_data_readme_has_the_schema_table():
    text = (ROOT / "data" / "README.md").read_text(encoding="utf-8")
    assert schema_markdown() in text, "regenerate the table of data/README.md (see its header)"
    for col in ("fem_drag", "porosity", "dx", "balance_error", "status"):
        assert f"`{col}`" in text


def test_record_checksum_detects_corruption(tmp_path):
    rec = {c: None for c in COLUMNS}
    rec.update(case_id="X-1", status="failed", error="boom", d=1e-3)
    path = write_record(tmp_path, rec)
    assert read_record(path)["error"] == "boom"
    assert not list(tmp_path.glob(".*.tmp"))  # atomic write leaves no temp file
    data = json.loads(path.read_text())
    data["d"] = 2e-3  # an edit without a new checksum
    path.write_text(json.dumps(data))
    with pytest.raises(RecordError, match="checksum"):
        read_record(path)
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(RecordError, match="unreadable"):
        read_record(path)


def test_lock_prevents_a_second_sweep(tmp_path):
    out = tmp_path / "ds"
    with sweep_lock(out):
        with pytest.raises(SweepLocked, match="another sweep"):
            Sweep(out, GOOD, resolution=RES, progress=False).run()
        r = run_cli(
            "--cases",
            cases_csv(tmp_path / "c.csv", GOOD),
            "--out",
            out,
            "--resolution",
            RES,
            timeout=120,
        )
        assert r.returncode == 3, r.stderr
        assert "another sweep" in r.stderr and f"pid {os.getpid()}" in r.stderr
    with sweep_lock(out):  # released
        pass
    assert not (out / "records").exists() or not list((out / "records").iterdir())


@pytest.mark.fem
def test_settings_of_a_dataset_cannot_change(local_sweep):
    out = local_sweep[0]
    with pytest.raises(ValueError, match="other settings"):
        Sweep(out, GOOD, resolution="production", clearance=CLEARANCE, progress=False).run()


def test_a_manifest_written_before_new_mesh_fields_still_matches(tmp_path, caplog):
    # data/sweeps/*/sweep.json predate MeshParams.algorithm2d / lc_integration_precision; their
    # settings meant the defaults, so resuming them must not warn of changed mesh settings
    import dataclasses
    import logging

    from dragnet.unitcells import RESOLUTIONS

    out = tmp_path / "old"
    out.mkdir()
    mp = dataclasses.asdict(RESOLUTIONS["production-v1"])
    new_fields = ("algorithm2d", "lc_integration_precision", "packing_scale")
    old_mp = {k: v for k, v in mp.items() if k not in new_fields}
    man = {"resolution": "production-v1", "clearance": CLEARANCE, "mode": "cell", "stokes": {}}
    (out / "sweep.json").write_text(json.dumps(dict(man, mesh_params=old_mp)))
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        Sweep(
            out, [], resolution="production-v1", clearance=CLEARANCE, progress=False
        )._check_manifest()
    assert "changed" not in caplog.text
    (out / "sweep.json").write_text(json.dumps(dict(man, mesh_params=dict(old_mp, gap_n=0.5))))
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        Sweep(
            out, [], resolution="production-v1", clearance=CLEARANCE, progress=False
        )._check_manifest()
    assert "mesh settings of resolution 'production-v1' changed" in caplog.text
    # the manifest now names the current settings and keeps the former ones: said once
    man2 = json.loads((out / "sweep.json").read_text())
    assert man2["mesh_params"] == json.loads(json.dumps(mp))
    stored = man2["mesh_params_history"][0]["mesh_params"]
    assert stored == json.loads(json.dumps(dict(old_mp, gap_n=0.5)))
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        Sweep(
            out, [], resolution="production-v1", clearance=CLEARANCE, progress=False
        )._check_manifest()
    assert "changed" not in caplog.text


def _fake_ok_record(cid, name, mp):
    rec = {c: None for c in COLUMNS}
    rec.update(case_id=cid, status="ok", resolution=name, mesh_params=json.dumps(mp), d=1e-3)
    return rec


def test_consolidate_refuses_a_non_dataset_folder_and_warns_of_mixtures(tmp_path, caplog):
    import dataclasses
    import logging

    from dragnet.dataset import consolidate
    from dragnet.unitcells import RESOLUTIONS

    (tmp_path / "real.csv").write_text("keep me\n")
    with pytest.raises(ValueError, match="not a dataset folder \\(no records/"):
        consolidate(tmp_path, tmp_path / "real.csv")
    assert (tmp_path / "real.csv").read_text() == "keep me\n"
    out = tmp_path / "ds"
    prod = dataclasses.asdict(RESOLUTIONS["production"])
    coarse = dataclasses.asdict(RESOLUTIONS["coarse"])
    for cid, name, mp, x in (
        ("A", "production", prod, 1e-3),
        ("B", "production", prod, 1e-3),
        ("C", "coarse", coarse, 2e-3),
    ):
        rec = _fake_ok_record(cid, name, mp)
        rec.update(packing="SC", x=x, y=5e-3, z=5e-3)
        write_record(out / "records", rec)
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        cons = consolidate(out)
    assert cons.rows == 3 and cons.stale == {}
    assert "1 placement(s) stored under several case ids (first: ['A', 'B'])" in caplog.text
    assert "the SC records were made with 2 different settings" in caplog.text


def test_consolidate_leaves_out_the_records_a_sweep_would_recompute(tmp_path, caplog):
    # e.g. "production" refined for FCC and the folder consolidated before the FCC cases are
    # redone: their rows would carry the name of settings they were not meshed with
    import dataclasses
    import logging

    from dragnet.unitcells import RESOLUTIONS

    out = tmp_path / "ds"
    Sweep(out, [], resolution="coarse", clearance=CLEARANCE)._check_manifest()  # no solve
    coarse = dataclasses.asdict(RESOLUTIONS["coarse"])
    other = dataclasses.asdict(RESOLUTIONS["coarse"].refined(0.5))
    fine = dataclasses.asdict(RESOLUTIONS["fine"])
    cases = {k: _case("SC", 1e-3, 0.005, 0.005, 0.001 * k) for k in range(1, 6)}
    stored = {
        1: dict(resolution="coarse", mesh_params=json.dumps(coarse)),  # stands
        2: dict(resolution="coarse", mesh_params=json.dumps(other)),  # meshed otherwise
        3: dict(resolution="fine", mesh_params=json.dumps(fine)),  # not this folder's
        4: dict(resolution="coarse", mesh_params=json.dumps(other), status="failed"),
        5: dict(resolution="coarse", mesh_params=json.dumps(coarse), clearance=1e-4),
    }
    for k, kw in stored.items():
        c = cases[k]
        rec = _fake_ok_record(c.case_id, "coarse", coarse)
        rec.update(packing="SC", x=c.x, y=c.y, z=c.z, clearance=CLEARANCE, mode="cell")
        write_record(out / "records", dict(rec, **kw))
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        cons = consolidate(out)
    assert [r["case_id"] for r in read_dataset_csv(cons.csv)] == [cases[1].case_id]
    assert set(cons.stale) == {cases[k].case_id for k in (2, 3, 4, 5)}
    assert "meshed otherwise than resolution 'coarse' now meshes SC" in cons.stale[cases[2].case_id]
    assert "differ from the folder's" in cons.stale[cases[3].case_id]
    assert "4 record(s) left out, a sweep of the folder would recompute them" in caplog.text
    # the sweep agrees, the failed record included: it failed with other mesh settings
    st = Sweep(out, list(cases.values()), resolution="coarse", clearance=CLEARANCE).status()
    assert st.counts["ok"] == 1 and st.counts["meshed_otherwise"] == 2, st.counts
    assert st.counts["other_settings"] == 2
    # without a manifest each record's own resolution name decides
    (out / "sweep.json").unlink()
    cons = consolidate(out)
    assert set(cons.stale) == {cases[k].case_id for k in (2, 4)}
    r = run_cli("--consolidate-only", "--out", out)
    assert r.returncode == 0 and "2 records left out" in r.stdout, r.stderr


def test_a_failed_record_stores_the_mesh_settings_it_failed_with():
    # (a worker lost to a crash or an out-of-memory kill, as a solve that raised)
    import dataclasses

    from dragnet.dataset._record import failed_record
    from dragnet.unitcells import RESOLUTIONS

    rec = failed_record(GOOD[0], "coarse", CLEARANCE, "cell", MemoryError("killed"))
    assert rec["status"] == "failed" and "MemoryError: killed" in rec["error"]
    want = json.loads(json.dumps(dataclasses.asdict(RESOLUTIONS["coarse"])))
    assert json.loads(rec["mesh_params"]) == want
    assert failed_record(GOOD[0], "no-such", CLEARANCE, "cell", "x")["mesh_params"] is None


def test_consolidate_gives_faxen_to_ok_rows_beside_an_invalid_failed_one(tmp_path):
    out = tmp_path / "ds"
    ok = _fake_ok_record("A", "coarse", {})
    ok.update(packing="SC", d=1e-3, x=5e-3, y=5e-3, z=5e-3, L=0.01, mesh_params=None)
    ok.pop("mirror")  # a record of version 1 (before mirror planes): solved whole
    bad = dict(ok, case_id="B", status="failed", x=0.02)  # outside the cell
    for rec in (ok, bad):
        write_record(out / "records", rec)
    rows = {r["case_id"]: r for r in read_dataset_csv(consolidate(out).csv)}
    assert rows["A"]["faxen"] is not None and 0 < rows["A"]["faxen"] < 1
    assert rows["B"]["faxen"] is None
    assert rows["A"]["mirror"] == "none" and rows["B"]["mirror"] == ""


def test_status_estimate_takes_the_time_of_the_kind_of_solve_a_run_makes(tmp_path):
    import dataclasses

    from dragnet.unitcells import MeshParams, table51_cases

    mp = MeshParams(scale=1.7)
    half = 0.005
    grid = table51_cases("SC", clearance=CLEARANCE)
    x_only = [c for c in grid if c.x == half and c.z != half]
    neither = [c for c in grid if c.x != half and c.z != half]
    done, on_x = x_only[:1] + neither[:1], x_only[1]
    off = neither[1]
    # 2 pm off the plane: the solve uses no plane, nor may the estimate
    near = GridCase("near", "SC", on_x.d, half + 2e-12, on_x.y, on_x.z)
    out = tmp_path / "s"
    for c, label, t in ((done[0], "x", 10.0), (done[1], "none", 40.0)):
        rec = _fake_ok_record(c.case_id, "custom", dataclasses.asdict(mp))
        rec.update(packing="SC", d=c.d, x=c.x, y=c.y, z=c.z, clearance=CLEARANCE, mode="cell")
        write_record(out / "records", dict(rec, mirror=label, wall_time_s=t))
    kw = dict(resolution=mp, clearance=CLEARANCE, progress=False)
    sweep = Sweep(out, done + [on_x, off, near], symmetry=True, **kw)
    assert UnitCell(near.params(clearance=CLEARANCE)).mirror_planes() == (False, False)
    assert [sweep._planes_of(c) for c in (on_x, off, near)] == ["x", "none", "none"]
    st = sweep.status()
    assert st.to_run == 3 and st.estimated_s == pytest.approx(10.0 + 40.0 + 40.0)
    # without --symmetry every case is solved whole
    st = Sweep(out, done + [on_x, off, near], **kw).status()
    assert st.estimated_s == pytest.approx(3 * 40.0)  # the whole cells' median


def test_sweep_refuses_a_start_method_whose_workers_cannot_check_their_parent(tmp_path):
    from dragnet.dataset import Sweep

    with pytest.raises(ValueError, match="mp_context='forkserver' is not one of"):
        Sweep(tmp_path / "s", [GOOD[0]], resolution=RES, mp_context="forkserver")
    assert not (tmp_path / "s").exists()


def test_relabel_names_records_after_their_own_mesh_settings(tmp_path):
    # "production" moved to finer settings: records computed with the first ones (stored
    # without the newer MeshParams fields) become "production-v1", and records of the new
    # settings made under their former name "accurate" become "production"
    import dataclasses

    from dragnet.dataset import relabel_resolutions
    from dragnet.unitcells import RESOLUTIONS

    v1 = dataclasses.asdict(RESOLUTIONS["production-v1"])
    v1_old = {k: v for k, v in v1.items() if k not in ("algorithm2d", "packing_scale")}
    prod = dataclasses.asdict(RESOLUTIONS["production"])
    old, new = tmp_path / "old", tmp_path / "new"
    for out, name, mp in ((old, "production", v1_old), (new, "accurate", prod)):
        for i in range(3):
            write_record(out / "records", _fake_ok_record(f"X-{i}", name, mp))
        man = {"resolution": name, "clearance": CLEARANCE, "mode": "cell", "stokes": {}}
        (out / "sweep.json").write_text(json.dumps(dict(man, mesh_params=mp)))
    (old / "records" / "X-9.json").write_text("{")  # an invalid file is left alone
    failed = dict(_fake_ok_record("X-3", "production", None), status="failed", mesh_params=None)
    write_record(old / "records", failed)  # no mesh settings: takes the folder's name
    assert relabel_resolutions(old) == {"relabelled": 4, "unchanged": 0, "invalid": 1}
    assert read_record(old / "records" / "X-3.json")["resolution"] == "production-v1"
    assert relabel_resolutions(new)["relabelled"] == 3
    for out, name in ((old, "production-v1"), (new, "production")):
        recs = [read_record(p) for p in sorted((out / "records").glob("X-[0-2].json"))]
        assert [r["resolution"] for r in recs] == [name] * 3  # checksums valid (read_record)
        assert json.loads((out / "sweep.json").read_text())["resolution"] == name
        assert relabel_resolutions(out)["relabelled"] == 0  # idempotent
        # a resumed sweep with the new name accepts the folder
        Sweep(out, [], resolution=name, clearance=CLEARANCE, progress=False)._check_manifest()
    write_record(new / "records", _fake_ok_record("X-5", "production-v1", v1))
    with pytest.raises(ValueError, match="mixes records of resolutions"):
        relabel_resolutions(new)


def test_relabel_gives_a_folder_the_one_name_that_fits_all_its_packings(tmp_path, monkeypatch):
    # "production" moves to settings finer on SC only and its former settings become
    # "production-v2": the old folder's SC records fit "production-v2" alone, its FCC records
    # (meshed alike by both) both names, so the whole folder becomes "production-v2"; a folder
    # of the new settings under their interim name with FCC records copied in from the old
    # one becomes "production"; a resumed sweep accepts each under its new name
    import dataclasses

    from dragnet.dataset import relabel_resolutions
    from dragnet.unitcells import RESOLUTIONS, MeshParams

    before = MeshParams(scale=1.7, packing_h_large=(("FCC", 0.5),))
    after = dataclasses.replace(before, packing_h_large=(("FCC", 0.5), ("SC", 0.5)))
    sc, fcc = _case("SC", 1e-3, 0.005, 0.005, 0.005), _case("FCC", 1e-3, 0.005, 0.005, 0.005)
    old, new = tmp_path / "old", tmp_path / "new"
    for out, name, mp, cases in (
        (old, "production", before, (sc, fcc)),
        (new, "production-next", after, (sc,)),
    ):
        for case in cases:
            rec = _fake_ok_record(case.case_id, name, dataclasses.asdict(mp))
            write_record(
                out / "records", dict(rec, packing=case.packing, clearance=CLEARANCE, mode="cell")
            )
        man = {"resolution": name, "clearance": CLEARANCE, "mode": "cell", "stokes": {}}
        (out / "sweep.json").write_text(json.dumps(dict(man, mesh_params=dataclasses.asdict(mp))))
    # the FCC record copied as it is (name "production", the former settings)
    (new / "records" / f"{fcc.case_id}.json").write_bytes(
        (old / "records" / f"{fcc.case_id}.json").read_bytes()
    )
    monkeypatch.delitem(RESOLUTIONS, "production-next", raising=False)
    monkeypatch.setitem(RESOLUTIONS, "production", after)
    monkeypatch.setitem(RESOLUTIONS, "production-v2", before)
    assert relabel_resolutions(old) == {"relabelled": 2, "unchanged": 0, "invalid": 0}
    # (the copied FCC record carries "production" already)
    assert relabel_resolutions(new) == {"relabelled": 1, "unchanged": 1, "invalid": 0}
    for out, name in ((old, "production-v2"), (new, "production")):
        recs = [read_record(p) for p in sorted((out / "records").glob("*.json"))]
        assert [r["resolution"] for r in recs] == [name] * 2
        assert json.loads((out / "sweep.json").read_text())["resolution"] == name
        assert relabel_resolutions(out)["relabelled"] == 0  # idempotent
        Sweep(out, [], resolution=name, clearance=CLEARANCE, progress=False)._check_manifest()
    # SC records of both settings fit no one name
    rec = _fake_ok_record("SC-other", "production-v2", dataclasses.asdict(before))
    write_record(new / "records", dict(rec, packing="SC", clearance=CLEARANCE, mode="cell"))
    with pytest.raises(ValueError, match="mixes records of resolutions"):
        relabel_resolutions(new)
    # stored settings that no longer read as MeshParams are "custom", not the folder's name
    rec = dict(_fake_ok_record("FCC-odd", "production-v2", None), mesh_params='{"scale": -1}')
    write_record(old / "records", dict(rec, packing="FCC", clearance=CLEARANCE, mode="cell"))
    with pytest.raises(ValueError, match=r"mixes records of resolutions \['custom', "):
        relabel_resolutions(old)


def test_finish_recompute_folds_v3_into_the_committed_csvs(tmp_path, monkeypatch):
    # scripts/finish_recompute.py on a miniature data/: v2 sets (SC and FCC records of the
    # former settings) and v3 sets (SC records of the new ones); it refuses before the rename
    # and with a case missing, then copies the FCC records, names the folders production-v2
    # and production, keeps the v2 CSVs in v2/ (same rows) and is idempotent
    import dataclasses
    import runpy

    from dragnet.unitcells import RESOLUTIONS, MeshParams

    finish = runpy.run_path(str(Path(__file__).parents[1] / "scripts/finish_recompute.py"))
    finish = finish["finish"]
    before = MeshParams(scale=1.7, packing_h_large=(("FCC", 0.5),))
    after = dataclasses.replace(before, packing_h_large=(("FCC", 0.5), ("SC", 0.5)))
    monkeypatch.setitem(RESOLUTIONS, "production", before)
    monkeypatch.setitem(RESOLUTIONS, "production-next", after)
    data = tmp_path / "data"
    cases = [_case("SC", 1e-3, 0.005, 0.005, 0.001 * k) for k in (4, 5)]
    cases.append(_case("FCC", 1e-3, 0.005, 0.005, 0.005))
    for name in ("table51", "random_holdout", "random_select"):
        for v, res, mp, todo in (
            ("v2", "production", before, cases),
            ("v3", "production-next", after, cases[:2]),
        ):
            out = data / "sweeps" / f"{name}-{v}"
            for i, case in enumerate(todo):
                rec = _fake_ok_record(case.case_id, res, dataclasses.asdict(mp))
                rec.update(packing=case.packing, clearance=CLEARANCE, mode="cell", L=0.01)
                rec.update(d=case.d, x=case.x, y=case.y, z=case.z)
                write_record(out / "records", dict(rec, fem_fy=1.0 + i + (v == "v3")))
            man = {"resolution": res, "clearance": CLEARANCE, "mode": "cell", "stokes": {}}
            man["mesh_params"] = dataclasses.asdict(mp)
            (out / "sweep.json").write_text(json.dumps(man))
        consolidate(data / "sweeps" / f"{name}-v2", data / f"{name}.csv")
    committed = (data / "table51.csv").read_text()
    with pytest.raises(SystemExit, match="not meshed as 'production' meshes SC"):
        finish(data)  # before the rename
    monkeypatch.delitem(RESOLUTIONS, "production-next")
    monkeypatch.setitem(RESOLUTIONS, "production", after)
    monkeypatch.setitem(RESOLUTIONS, "production-v2", before)
    gone = data / "sweeps" / "random_select-v3" / "records" / f"{cases[0].case_id}.json"
    kept = gone.read_bytes()
    gone.unlink()
    with pytest.raises(SystemExit, match="lacks 1 of the 2 SC and BCC cases"):
        finish(data)
    gone.write_bytes(kept)
    summary = finish(data)
    assert [summary[n]["fcc_copied"] for n in ("table51", "random_holdout")] == [1, 1]
    for name in ("table51", "random_holdout", "random_select"):
        new = read_dataset_csv(data / f"{name}.csv")
        old = read_dataset_csv(data / "v2" / f"{name}.csv")
        assert [r["resolution"] for r in new] == ["production"] * 3
        assert [r["resolution"] for r in old] == ["production-v2"] * 3
        # (sorted by case id: FCC first) the FCC record as it was, the v3 SC drags
        assert [r["fem_fy"] for r in new] == [3.0, 2.0, 3.0]
        assert [r["fem_fy"] for r in old] == [3.0, 1.0, 2.0]
    assert (data / "v2" / "table51.csv").read_text() == committed.replace(
        ",production,", ",production-v2,"
    )
    again = finish(data)
    assert again["table51"]["fcc_copied"] == 0
    assert again["table51"]["relabel_v3"]["relabelled"] == 0


def test_a_resolution_refined_for_one_packing_keeps_the_other_packings_records(tmp_path):
    # "production" refined its FCC meshes only: resuming recomputes the FCC records (their
    # settings mesh FCC otherwise) and keeps the SC ones, which keep the name
    import dataclasses

    from dragnet.dataset import relabel_resolutions
    from dragnet.dataset._sweep import SweepSummary, _name_of
    from dragnet.unitcells import RESOLUTIONS, MeshParams

    before = MeshParams(scale=1.7)
    after = dataclasses.replace(before, packing_h_large=(("FCC", 0.5),))
    sc, fcc = _case("SC", 1e-3, 0.005, 0.005, 0.005), _case("FCC", 1e-3, 0.005, 0.005, 0.005)
    out = tmp_path / "sweep"
    for case in (sc, fcc):
        rec = _fake_ok_record(case.case_id, "custom", dataclasses.asdict(before))
        write_record(
            out / "records", dict(rec, packing=case.packing, clearance=CLEARANCE, mode="cell")
        )
    sweep = Sweep(out, [sc, fcc], resolution=after, clearance=CLEARANCE, progress=False)
    summary = SweepSummary(out_dir=str(out), total=2)
    todo, _, _ = sweep._classify(summary)
    assert [c.case_id for c in todo] == [fcc.case_id] and summary.skipped == 1
    # names per packing: the settings "production-v2" had before its FCC refinement name SC
    # records "production-v2" still, FCC records nothing
    prod = RESOLUTIONS["production-v2"]
    assert dict(prod.packing_h_large) == {"FCC": 0.5}
    old_prod = dataclasses.asdict(dataclasses.replace(prod, packing_h_large=()))
    assert _name_of(old_prod, "SC") == "production-v2"
    assert _name_of(old_prod, "BCC", prefer="production-v2") == "production-v2"
    assert _name_of(old_prod, "FCC") == _name_of(old_prod) == "custom"
    # "production" refined SC and BCC since: both names mesh FCC alike
    assert _name_of(dataclasses.asdict(prod), "FCC") == "production-v2"
    assert _name_of(dataclasses.asdict(prod), "FCC", prefer="production") == "production"
    assert _name_of(dataclasses.asdict(prod), "SC", prefer="production") == "production-v2"
    assert relabel_resolutions(out) == {"relabelled": 0, "unchanged": 2, "invalid": 0}
    # "fast" and "production-v2" mesh BCC alike: a BCC record keeps whichever name it has
    fast = dataclasses.asdict(RESOLUTIONS["fast"])
    assert _name_of(fast, "BCC", prefer="fast") == "fast"
    assert _name_of(fast, "BCC", prefer="production-v2") == "production-v2"
    assert _name_of(fast, "SC", prefer="production-v2") == "fast"


def test_a_record_of_another_pressure_drop_or_viscosity_is_not_trusted(tmp_path):
    import dataclasses

    from dragnet.unitcells import MeshParams

    mp = MeshParams(scale=1.7)
    cases = [_case("FCC", 1e-3, 0.005, 0.005, 0.001 * k) for k in (1, 2, 3)]
    out = tmp_path / "s"
    stored = (dict(dp=1.0, mu=1e-3), dict(dp=2.0, mu=1e-3), dict(dp=None, mu=None))
    for c, kw in zip(cases, stored, strict=True):
        rec = _fake_ok_record(c.case_id, "custom", dataclasses.asdict(mp))
        rec.update(packing="FCC", clearance=CLEARANCE, mode="cell", **kw)
        write_record(out / "records", rec)
    # (no manifest: removed, say; each record's own dp and mu decide; None: not stored)
    st = Sweep(out, cases, resolution=mp, clearance=CLEARANCE, progress=False).status()
    assert (st.counts["ok"], st.counts["other_settings"]) == (2, 1)
    kw = dict(resolution=mp, clearance=CLEARANCE, progress=False, stokes_kw={"dp": 2.0})
    st = Sweep(out, cases, **kw).status()
    assert (st.counts["ok"], st.counts["other_settings"]) == (2, 1)
    kw["stokes_kw"] = {"mu": 2e-3}
    assert Sweep(out, cases, **kw).status().counts["other_settings"] == 2


def test_other_custom_mesh_settings_or_another_stack_are_not_mixed_in_silently(tmp_path, caplog):
    from dragnet.dataset._sweep import stack_versions
    from dragnet.unitcells import MeshParams

    cases = [_case("SC", 1e-3, 0.005, 0.005, 0.005)]
    out = tmp_path / "s"
    kw = dict(clearance=CLEARANCE, progress=False)
    Sweep(out, cases, resolution=MeshParams(scale=1.7), **kw)._check_manifest()
    man = json.loads((out / "sweep.json").read_text())
    assert man["stack"] == stack_versions() and set(man["stack"]) == {"dolfinx", "gmsh", "petsc"}
    # two custom settings are two datasets: refused, as another named resolution is
    with pytest.raises(ValueError, match="other custom mesh settings"):
        Sweep(out, cases, resolution=MeshParams(scale=1.5), **kw).status()
    # a folder started on another stack: said on resume
    man["stack"] = dict(man["stack"], gmsh="4.7")
    (out / "sweep.json").write_text(json.dumps(man))
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        Sweep(out, cases, resolution=MeshParams(scale=1.7), **kw)._check_manifest()
    assert "'gmsh': '4.7'" in caplog.text and "this run uses" in caplog.text
    # and a consolidation of records of two stacks says so too
    import dataclasses

    mp = dataclasses.asdict(MeshParams(scale=1.7))
    more = [_case("SC", 1e-3, 0.005, 0.005, 0.001 * k) for k in (6, 7)]
    for c, gmsh in zip(more, ("4.8.4", "4.13.1"), strict=True):
        rec = _fake_ok_record(c.case_id, "custom", mp)
        rec.update(packing="SC", x=c.x, y=c.y, z=c.z, clearance=CLEARANCE, mode="cell")
        rec["versions"] = json.dumps({"dolfinx": "0.5.2", "gmsh": gmsh, "petsc": "3.18.5"})
        write_record(out / "records", rec)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="dragnet.dataset"):
        consolidate(out)
    assert "the SC records were made with 2 different settings" in caplog.text


def test_status_counts_every_record_state_without_solving(tmp_path):
    import dataclasses

    from dragnet.unitcells import MeshParams

    mp = MeshParams(scale=1.7)
    # valid placements (the CLI refuses others): along z through the octahedral hole
    cases = [_case("FCC", 1e-3, 0.005, 0.005, round(0.004 + 0.0002 * k, 7)) for k in range(1, 9)]
    out = tmp_path / "s"
    settings = dict(clearance=CLEARANCE, mode="cell")

    def put(case, **kw):
        rec = _fake_ok_record(case.case_id, "custom", dataclasses.asdict(mp))
        write_record(out / "records", dict(rec, packing="FCC", **{**settings, **kw}))

    put(cases[0], wall_time_s=40.0, mirror="x")  # ok, solved on the plane x = L/2
    put(cases[1], status="failed")
    put(cases[2], mode="periodic")  # other settings
    put(cases[3], mesh_params=json.dumps(dataclasses.asdict(mp.refined(0.5))))
    (out / "records" / f"{cases[4].case_id}.json").write_text("{")  # corrupt
    # cases[5]: missing
    put(cases[6], d=2e-3)  # the case id of another placement (ids reused)
    put(cases[7], mesh_params='{"scale": -1.0}')  # stored, but not valid settings now
    sweep = Sweep(out, cases, resolution=mp, clearance=CLEARANCE, progress=False)
    st = sweep.status()
    assert st.counts == dict(
        ok=1,
        failed=1,
        missing=1,
        corrupt=1,
        other_settings=1,
        meshed_otherwise=2,
        stale_image=0,
        other_case=1,
    )
    assert (st.total, st.to_run, st.complete) == (8, 5, False)
    # the estimate: the median time of the ok records of the packing (of its kind if known)
    assert st.mirror == {"x": 1} and st.estimated_s == pytest.approx(5 * 40.0)
    assert "1 x)" in st.format() and "0.1 worker-hours" in st.format()
    again = Sweep(out, cases, resolution=mp, clearance=CLEARANCE, retry_failed=True).status()
    assert again.to_run == 6 and again.estimated_s == pytest.approx(6 * 40.0)
    assert (
        Sweep(out, [_case("SC", 1e-3, 0.005, 0.005, 0.005)], resolution=mp).status().estimated_s
        is None
    )
    # a run refuses before solving or writing anything, naming the case and both placements
    with pytest.raises(ValueError, match=rf"{cases[6].case_id} \(FCC d=0.002 at"):
        sweep.run()
    assert not (out / "sweep.json").exists()
    assert Sweep(out, cases[:1], resolution=mp, clearance=CLEARANCE).status().complete
    assert sorted(p.name for p in (out / "records").iterdir()) == sorted(
        f"{c.case_id}.json" for c in cases[:5] + cases[6:]
    )  # nothing written
    # the CLI: a complete sweep exits 0, an incomplete one 1, --json as the dataclass
    args = ["--cases", cases_csv(tmp_path / "c.csv", cases[:1]), "--status", "--json"]
    r = run_cli(*args, "--out", out, "--resolution", "coarse")
    assert r.returncode == 1, r.stderr  # another resolution: its record is not ok for it
    assert json.loads(r.stdout)["counts"]["other_settings"] == 1
    # a folder started with other settings: --status refuses as a run does
    Sweep(out, [], resolution="coarse", clearance=CLEARANCE)._check_manifest()  # no solve
    r = run_cli(*args, "--out", out, "--resolution", "fine")
    assert r.returncode == 2 and "holds a dataset with other settings" in r.stderr, r.stderr


def _image(case, transform="xz", L=0.01):
    """The image of a case under a symmetry of the cell problem."""
    x, y, z = case.x, case.y, case.z
    if transform in ("y", "xz+y"):
        y = round(L - y, 10)
    if transform in ("xz", "xz+y"):
        x, z = z, x
    return _case(case.packing, case.d, x, y, z)


def _solved_like(case, mp, **fem):
    """A fake ok record of ``case`` with its cell's true geometry (no solve)."""
    import dataclasses

    cell = UnitCell(case.params(clearance=CLEARANCE))
    rec = _fake_ok_record(case.case_id, "custom", dataclasses.asdict(mp))
    rec.update(cell.features(), L=cell.L, packing=case.packing, d=case.d)
    rec.update(x=case.x, y=case.y, z=case.z, clearance=CLEARANCE, mode="cell", **fem)
    return rec


#: an SC grid case off the planes x = z, x = L/2, z = L/2 and y = L/2
SC_A = _case("SC", 1e-4, 0.0055, 0.0035, 0.006)


@pytest.mark.parametrize(
    "transform, forces, mirror",
    [
        ("xz", (-2e-9, 5e-8, 1e-9), "x"),
        ("y", (-1e-9, 5e-8, 2e-9), "z"),
        ("xz+y", (2e-9, 5e-8, -1e-9), "x"),
    ],
)
def test_reflect_record_is_the_image_of_its_source_and_refuses_other_cells(
    tmp_path, transform, forces, mirror
):
    from dragnet.dataset import reflect_record
    from dragnet.unitcells import MeshParams

    mp = MeshParams(scale=1.7)
    fem = dict(fem_drag=0.25, fem_fx=1e-9, fem_fy=5e-8, fem_fz=-2e-9, mirror="z", n_cells=7)
    src = _solved_like(SC_A, mp, **fem)
    b = _image(SC_A, transform)
    rec = reflect_record(src, b)
    assert rec["case_id"] == b.case_id and rec["reflected_from"] == SC_A.case_id
    assert rec["reflection"] == transform
    assert (rec["x"], rec["y"], rec["z"]) == (b.x, b.y, b.z)
    assert (rec["fem_fx"], rec["fem_fy"], rec["fem_fz"]) == forces
    assert rec["mirror"] == mirror and rec["fem_drag"] == 0.25 and rec["n_cells"] == 7
    own = UnitCell(b.params(clearance=CLEARANCE)).features()
    assert {k: rec[k] for k in own} == own  # computed for the image's own cell
    # the offsets to the nearest large sphere map as the positions do
    sign_y = -1 if "y" in transform else 1
    dx, dy, dz = src["dx"], sign_y * src["dy"], src["dz"]
    if "xz" in transform:
        dx, dz = dz, dx
    assert (rec["dx"], rec["dy"], rec["dz"]) == pytest.approx((dx, dy, dz), abs=1e-15)
    assert set(COLUMNS) <= set(rec)
    times = ("started", "finished", "wall_time_s")
    again = reflect_record(src, b, transform=transform)  # the map named: the same record
    assert {k: v for k, v in again.items() if k not in times} == {
        k: v for k, v in rec.items() if k not in times
    }
    # a valid record file (checksum), read back unchanged
    back = read_record(write_record(tmp_path, rec))
    assert {k: v for k, v in back.items() if k != "checksum"} == rec
    with pytest.raises(ValueError, match="only ok records"):
        reflect_record(dict(src, status="failed"), b)
    with pytest.raises(ValueError, match="itself the image of"):
        reflect_record(rec, SC_A)
    with pytest.raises(ValueError, match="placement of .* itself"):
        reflect_record(src, SC_A)
    other = next(t for t in ("xz", "y") if t != transform)
    with pytest.raises(ValueError, match=f"is not the image of .* under '{other}'"):
        reflect_record(src, b, transform=other)
    with pytest.raises(ValueError, match="is not an image of"):
        reflect_record(src, _case("SC", 2e-4, b.x, b.y, b.z))
    with pytest.raises(ValueError, match="under any of"):
        reflect_record(src, _case("SC", 1e-4, b.x, 0.0045, b.z))
    with pytest.raises(ValueError, match="porosity"):  # not the cell it claims to be
        reflect_record(dict(src, porosity=src["porosity"] * (1 + 1e-9)), b)


def test_a_reflect_sweep_solves_one_cell_of_each_orbit(tmp_path):
    from dragnet.dataset._record import record_settings
    from dragnet.unitcells import MeshParams, table51_cases

    mp = MeshParams(scale=1.7)
    grid = table51_cases("SC", clearance=CLEARANCE)
    off = [c for c in grid if c.x < c.z and c.y < 0.005][:3]
    (a, c, f), (b, d, g) = off, [_image(x) for x in off]
    e = next(c for c in grid if c.x == c.z and c.y == 0.005)  # its own image under all maps
    out = tmp_path / "s"
    fem = dict(fem_drag=0.25, fem_fx=1e-9, fem_fy=5e-8, fem_fz=-2e-9, mirror="none")
    write_record(out / "records", _solved_like(c, mp, wall_time_s=30.0, **fem))
    write_record(out / "records", dict(_solved_like(f, mp, **fem), status="failed"))
    kw = dict(resolution=mp, clearance=CLEARANCE, progress=False)
    cases = [a, b, c, d, e, f, g]
    st = Sweep(out, cases, reflect=True, **kw).status()
    # a and b both to run: a is solved, b imaged after it; d is the image of the ok c; e is
    # its own image; f failed, so its image g is solved, and f (skipped as a solve) imaged
    assert (st.to_run, st.to_reflect) == (3, 3) and st.estimated_s == pytest.approx(3 * 30.0)
    assert "3 to run and 3 to image" in st.format()
    plain = Sweep(out, cases, **kw).status()
    assert (plain.to_run, plain.to_reflect) == (5, 0)
    # a whole orbit: one solve for four cells
    orbit = [a, *(_image(a, t) for t in ("xz", "y", "xz+y"))]
    assert len({o.case_id for o in orbit}) == 4
    st = Sweep(out, orbit, reflect=True, **kw).status()
    assert (st.to_run, st.to_reflect) == (1, 3)
    sweep = Sweep(out, orbit, reflect=True, **kw)
    solve, now, later = sweep._reflection_plan(orbit, record_settings(sweep._settings()))
    assert solve == [a] and now == [] and later == {a.case_id: orbit[1:]}
    # a run of the ok case and its images solves nothing: the images are written at the start
    c_orbit = [c, d, _image(c, "y"), _image(c, "xz+y")]
    s = Sweep(out, c_orbit, reflect=True, **kw).run()
    assert (s.done, s.reflected, s.skipped, s.complete) == (0, 3, 1, True)
    assert "3 imaged (symmetry)" in s.format()
    rd = read_record(out / "records" / f"{d.case_id}.json")
    assert rd["reflected_from"] == c.case_id and rd["fem_fz"] == 1e-9 and rd["reflection"] == "xz"
    ry = read_record(out / "records" / f"{c_orbit[2].case_id}.json")
    assert ry["reflection"] == "y" and (ry["fem_fx"], ry["fem_fz"]) == (-1e-9, 2e-9)
    rc = read_record(out / "records" / f"{c.case_id}.json")
    assert len(swap_pairs([rc, rd])) == 1 and swap_pairs([rc, rd], reflected=False) == []
    st = Sweep(out, c_orbit, **kw).status()  # counted as done by any sweep
    assert st.complete and st.reflected == 3 and "(3 of them images)" in st.format()
    again = Sweep(out, c_orbit, reflect=True, **kw).run()
    assert (again.reflected, again.skipped) == (0, 4)
    # an image does not outlive its source: a lost source makes its images stale, and the
    # orbit is solved and imaged anew
    (out / "records" / f"{c.case_id}.json").unlink()
    st = Sweep(out, c_orbit, reflect=True, **kw).status()
    assert st.counts["stale_image"] == 3 and (st.to_run, st.to_reflect) == (1, 3)
    rows = read_dataset_csv(consolidate(out, out / "d.csv").csv)
    assert not [r for r in rows if r["case_id"] in {m.case_id for m in c_orbit}]
    # nor one whose source changed since (a run without --reflect solved it again)
    write_record(out / "records", _solved_like(c, mp, wall_time_s=30.0, **dict(fem, fem_drag=0.3)))
    st = Sweep(out, c_orbit, reflect=True, **kw).status()
    assert st.counts["stale_image"] == 3 and (st.to_run, st.to_reflect) == (0, 3)
    rows = read_dataset_csv(consolidate(out, out / "d.csv").csv)
    assert [r["case_id"] for r in rows if r["case_id"] in {m.case_id for m in c_orbit}] == [
        c.case_id
    ]
    # the plan: cases in any order (the first of an orbit in the sweep's order is solved), a
    # skipped failed case imaged, and with --retry-failed a case that has not failed preferred
    out2 = tmp_path / "p"
    shuffled = [orbit[2], orbit[0], orbit[3]]  # orbit[1] has a failed record
    write_record(out2 / "records", dict(_solved_like(orbit[1], mp, **fem), status="failed"))
    sweep = Sweep(out2, orbit, reflect=True, **kw)
    mine = record_settings(sweep._settings())
    solve, now, later = sweep._reflection_plan(shuffled, mine)
    assert solve == [orbit[2]] and later == {orbit[2].case_id: [orbit[0], orbit[3], orbit[1]]}
    write_record(out2 / "records", dict(_solved_like(orbit[2], mp, **fem), status="failed"))
    retry = Sweep(out2, orbit, reflect=True, retry_failed=True, **kw)
    solve, now, later = retry._reflection_plan([orbit[2], orbit[1], *orbit[::3]], mine)
    assert solve == [orbit[0]] and later == {orbit[0].case_id: [orbit[2], orbit[1], orbit[3]]}
    with pytest.raises(ValueError, match="reflect=True needs mode='cell'"):
        Sweep(out, c_orbit, reflect=True, resolution=mp, mode="periodic")
    # the CLI
    src = cases_csv(tmp_path / "c.csv", [a, b])
    r = run_cli("--cases", src, "--out", tmp_path / "n", "--reflect", "--status", "--json")
    assert r.returncode == 1, r.stderr
    assert (json.loads(r.stdout)["to_run"], json.loads(r.stdout)["to_reflect"]) == (1, 1)
    r = run_cli("--consolidate-only", "--out", out, "--reflect")
    assert r.returncode == 2 and "--reflect chooses how cases are solved" in r.stderr


def test_a_reflect_run_solves_another_cell_when_a_source_fails_or_an_image_cannot_be_made(
    tmp_path, monkeypatch
):
    from dragnet.dataset import _symmetry
    from dragnet.dataset._record import failed_record
    from dragnet.unitcells import MeshParams, table51_cases

    mp = MeshParams(scale=1.7)
    a = next(c for c in table51_cases("SC", clearance=CLEARANCE) if c.x < c.z and c.y < 0.005)
    orbit = [a, *(_image(a, t) for t in ("xz", "y", "xz+y"))]
    fem = dict(fem_drag=0.25, fem_fx=1e-9, fem_fy=5e-8, fem_fz=-2e-9, mirror="none")
    kw = dict(resolution=mp, clearance=CLEARANCE, progress=False, reflect=True)
    calls, fails = [], set()

    def fake_execute(self, pools, todo, on_record):  # solves without meshing
        for case in todo:
            calls.append(case.case_id)
            if case.case_id in fails:
                on_record(failed_record(case, mp, CLEARANCE, "cell", "RuntimeError: injected"))
            else:
                on_record(dict(_solved_like(case, mp, **fem), wall_time_s=1.0))

    monkeypatch.setattr(Sweep, "_execute", fake_execute)
    # the source fails: another cell of the orbit is solved in the same run, and the failed
    # cell imaged with the others
    fails.add(a.case_id)
    s = Sweep(tmp_path / "f", orbit, **kw).run()
    assert calls == [a.case_id, orbit[1].case_id]
    assert (s.done, s.failed, s.reflected, s.complete) == (1, 1, 3, True)
    recs = _records(tmp_path / "f")
    assert recs[a.case_id]["reflected_from"] == orbit[1].case_id
    # both fail: the rest is left for the next run, which does not call the run complete
    calls.clear()
    fails.add(orbit[1].case_id)
    s = Sweep(tmp_path / "ff", orbit, **kw).run()
    assert calls == [a.case_id, orbit[1].case_id] and s.reflected == 0
    assert s.left == sorted(m.case_id for m in orbit[2:]) and not s.complete
    assert "left for the next run: 2 cases" in s.format()
    # an image that cannot be made: its cell is solved instead
    calls.clear()
    fails.clear()
    real = _symmetry.reflect_record

    def picky(source, case, *args, **kwargs):
        if _case_id(case) == orbit[2].case_id:
            raise ValueError("injected")
        return real(source, case, *args, **kwargs)

    monkeypatch.setattr(_symmetry, "reflect_record", picky)
    s = Sweep(tmp_path / "u", orbit, **kw).run()
    assert calls == [a.case_id, orbit[2].case_id]
    assert (s.done, s.reflected, s.complete) == (2, 2, True)
    assert not _records(tmp_path / "u")[orbit[2].case_id].get("reflected_from")


def _case_id(case):
    return case["case_id"] if isinstance(case, dict) else case.case_id


def test_cli_case_sources_and_bad_input(tmp_path):
    r = run_cli("--grid", "BCC", "--limit", "0", "--out", tmp_path / "g", "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert (s["total"], s["done"], s["complete"]) == (0, 0, True)
    r = run_cli("--random", "3", "--out", tmp_path / "r")
    assert r.returncode == 2 and "--packing" in r.stderr
    r = run_cli("--out", tmp_path / "n")
    assert r.returncode == 2 and "--grid" in r.stderr
    r = run_cli("--grid", "SC", "--random", "2", "--out", tmp_path / "n")
    assert r.returncode == 2  # one source only
    r = run_cli("--grid", "SC", "--out", tmp_path / "m", "--executor", "mpi")
    assert r.returncode == 2 and "mpi4py.futures" in r.stderr  # not launched under mpirun
    assert not (tmp_path / "m").exists()
    # conflicting or unusable options: refused before anything is read or written
    (tmp_path / "adir").mkdir()
    (tmp_path / "empty.csv").write_text("case_id,packing,d,x,y,z\n")
    for args, needle in [
        (["--consolidate-only", "--status"], "--status and --consolidate-only exclude"),
        (["--consolidate-only", "--symmetry"], "--symmetry chooses how cases are solved"),
        (["--consolidate-only", "--limit", "3", "--shuffle"], "--limit, --shuffle choose which"),
        (["--consolidate-only", "--retry-failed"], "--retry-failed choose which cases"),
        (["--cases", tmp_path / "empty.csv"], "empty.csv' lists none"),
        (["--grid", "SC", "--packing", "BCC"], "--packing=BCC applies to --random only"),
        (["--grid", "SC", "--progress", "--no-progress"], "--progress and --no-progress"),
        (["--random", "3", "--packing", "SC", "--seed", "-1"], "--seed=-1 must be in"),
        (["--random", "-1", "--packing", "SC"], "--random=-1 must be >= 0"),
        (["--cases", tmp_path / "missing.csv", "--status"], "missing.csv': no such file"),
        (["--consolidate-only", "--csv", tmp_path / "adir"], "is a directory"),
        # a clearance that leaves no valid placement: said, not reported as a complete sweep
        (["--grid", "FCC", "--clearance", "0.01"], "no cases to run: the selection is empty"),
        (["--random", "3", "--packing", "FCC", "--clearance", "0.01"], "no valid FCC placement"),
    ]:
        r = run_cli(*args, "--out", tmp_path / "x")
        assert r.returncode == 2 and needle in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and r.stdout == ""
    assert not (tmp_path / "x").exists()
    # a folder that cannot be made: one line and exit 4, no traceback
    r = run_cli("--grid", "BCC", "--limit", "0", "--out", "/proc/dragnet-no-such-dir")
    assert r.returncode == 4 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("dragnet generate: error:") and len(r.stderr.splitlines()) == 1


def test_script_wrapper_help():
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "generate_dataset.py"), "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "--retry-failed" in r.stdout and "--executor" in r.stdout


# --- sweeps --------------------------------------------------------------------------------
@pytest.mark.fem
def test_local_sweep_and_consolidation(local_sweep):
    out, s, cons, elapsed = local_sweep
    print(f"local sweep of 3 cases (2 workers): {elapsed:.1f} s")
    assert (s.total, s.done, s.failed, s.skipped) == (3, 2, 1, 0)
    assert s.failed_cases == [BAD.case_id] and not s.complete
    assert s.balance_error["n"] == 2 and 0 <= s.balance_error["max"] < 0.05
    recs = _records(out)
    assert set(recs) == {c.case_id for c in [*GOOD, BAD]}
    bad = recs[BAD.case_id]
    assert bad["status"] == "failed" and "PlacementError" in bad["error"]
    assert "overlaps large sphere 'body'" in bad["error"] and bad["fem_drag"] is None
    for c in GOOD:
        r = recs[c.case_id]
        assert r["status"] == "ok" and r["error"] == ""
        assert 0 < r["fem_drag"] < 0.05 and r["fem_fy"] == pytest.approx(r["fem_drag"] * 1e-4)
        assert r["fem_drag_surface"] == pytest.approx(r["fem_drag"], rel=0.2)
        assert r["porosity"] < r["porosity_skeleton"]
        assert r["porosity_mesh"] == pytest.approx(r["porosity"], abs=2e-3)
        assert r["solver"] and r["n_cells"] > 0 and r["n_dofs"] > r["n_cells"]
        assert json.loads(r["mesh_params"])["scale"] > 0
        assert "dolfinx" in json.loads(r["versions"])
        assert r["resolution"] == RES and r["clearance"] == CLEARANCE and r["mode"] == "cell"
        feats = UnitCell(c.params(clearance=CLEARANCE)).features()
        for k, v in feats.items():
            assert r[k] == v, k
        assert r["started"] < r["finished"] and r["started"].endswith("+00:00")
    log = (out / "sweep.log").read_text()
    assert "sweep started" in log and "sweep finished" in log and BAD.case_id in log
    assert (cons.rows, cons.ok, cons.failed, cons.invalid) == (3, 2, 1, {})


@pytest.mark.fem
def test_csv_schema(local_sweep):
    out, _, cons, _ = local_sweep
    with open(cons.csv, newline="") as f:
        header = next(csv.reader(f))
    assert header == list(COLUMNS)
    required = (
        "case_id packing d x y z d_over_D porosity dx dy dz cgm_v cgm_s fem_drag fem_fx "
        "fem_fy fem_fz balance_error n_cells n_dofs iterations wall_time_s status"
    ).split()
    assert set(required) <= set(header)
    rows = read_dataset_csv(cons.csv)
    assert [r["case_id"] for r in rows] == sorted(r["case_id"] for r in rows)
    recs = _records(out)
    for row in rows:
        assert row["status"] in ("ok", "failed")
        rec = recs[row["case_id"]]
        for name, col in SCHEMA.items():
            v = row[name]
            if name == "faxen":  # derived at consolidation, not stored in the records
                from dragnet.faxen import faxen_drag

                if rec["status"] != "ok":  # (an invalid placement may lie outside the cell)
                    assert v is None
                    continue
                want = faxen_drag(rec["packing"], rec["d"], [rec["x"], rec["y"], rec["z"]])[0]
                assert v == pytest.approx(want, rel=1e-12)
                continue
            if rec["status"] == "ok" or rec[name] is not None:
                if col.dtype == "float":
                    assert isinstance(v, float) and (math.isfinite(v)), name
                elif col.dtype == "int":
                    assert isinstance(v, int), name
            # the CSV holds the records' values exactly
            assert v == (
                rec[name] if rec[name] is not None else ("" if col.dtype == "str" else None)
            ), name


def test_run_case_with_a_non_finite_solution_is_a_failed_record(monkeypatch):
    # a solve that returns NaN must not be stored as ok (resume would trust it)
    import types

    import dragnet.stokes

    def fake_solve(cell, resolution, params, comm=None):
        nan = float("nan")
        force = types.SimpleNamespace(F=(0.0, nan, 0.0))
        diag = dict(flux=1.0, permeability=1.0, balance_error=nan, balance_error_variational=0.0)
        diag.update(n_cells=10, n_dofs=60, iterations=1, residual=1e-15)
        return types.SimpleNamespace(
            force=lambda name: force,
            small_drag_normalized=nan,
            small_drag_surface_normalized=nan,
            porosity=0.5,
            diagnostics=lambda: diag,
            mesh_params={},
            versions={},
            mirror_label="none",
        )

    from dragnet.dataset import run_case

    monkeypatch.setattr(dragnet.stokes, "solve", fake_solve)
    rec = run_case(GOOD[0], RES, CLEARANCE)
    assert rec["status"] == "failed", rec
    assert rec["error"].startswith("FloatingPointError: non-finite fem_drag=nan, fem_fy=nan")
    assert "balance_error=nan" in rec["error"] and rec["fem_drag"] is None
    assert rec["mirror"] is None  # no solve to speak of
    # every solver column empty, as data/README.md says of a failed record
    for k in ("flux", "permeability", "n_cells", "n_dofs", "iterations", "residual"):
        assert rec[k] is None, k
    assert rec["balance_error_variational"] is None and rec["porosity_mesh"] is None
    json.dumps(rec, allow_nan=False)


@pytest.mark.fem
def test_run_case_of_an_invalid_placement_is_a_failed_record():
    from dragnet.dataset import run_case

    rec = run_case(BAD, RES, CLEARANCE)
    assert set(COLUMNS) <= set(rec)
    assert rec["status"] == "failed" and rec["error"].startswith("PlacementError: small sphere")
    assert "Traceback" in rec["traceback"] and rec["fem_drag"] is None
    assert (rec["case_id"], rec["d"], rec["resolution"]) == (BAD.case_id, BAD.d, RES)
    json.dumps(rec, allow_nan=False)
    with pytest.raises(ValueError, match="overlaps"):
        run_case(BAD, RES, CLEARANCE, raise_errors=True)


@pytest.mark.fem
def test_consolidate_only_cli(local_sweep, tmp_path):
    out, _, cons, _ = local_sweep
    r = run_cli("--consolidate-only", "--out", out, "--csv", tmp_path / "sub" / "x.csv", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rows"] == 3
    assert (tmp_path / "sub" / "x.csv").read_bytes() == Path(cons.csv).read_bytes()


@pytest.mark.fem
def test_rerun_skips_everything(local_sweep, tmp_path):
    out = local_sweep[0]
    before = {p.name: p.stat().st_mtime_ns for p in (out / "records").iterdir()}
    t0 = time.perf_counter()
    s = Sweep(
        out, [*GOOD, BAD], resolution=RES, workers=2, clearance=CLEARANCE, progress=False
    ).run()
    assert time.perf_counter() - t0 < 10
    assert (s.done, s.failed, s.skipped, s.skipped_failed) == (0, 0, 2, 1)
    assert s.failed_cases == [BAD.case_id]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "records").iterdir()} == before


@pytest.mark.fem
def test_corrupt_record_is_detected_and_recomputed(local_sweep, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(local_sweep[0], out)
    old = _records(out)
    victim = out / "records" / f"{GOOD[1].case_id}.json"
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])  # truncated write
    (out / "records" / f".{victim.name}.abc.tmp").write_text("{")  # an interrupted write
    with pytest.raises(RecordError):
        read_record(victim)
    cons = consolidate(out, out / "partial.csv")
    assert cons.rows == 2 and list(cons.invalid) == [victim.name]  # never read as data
    s = Sweep(out, [*GOOD, BAD], resolution=RES, clearance=CLEARANCE, progress=False).run()
    assert (s.done, s.skipped, s.skipped_failed, s.recomputed_corrupt) == (1, 1, 1, 1)
    new = read_record(victim)
    assert {k: new[k] for k in PHYSICS} == {k: old[victim.stem][k] for k in PHYSICS}
    assert not list((out / "records").glob(".*.tmp"))
    assert "invalid record" in (out / "sweep.log").read_text()


@pytest.mark.fem
def test_symmetry_sweep_records_its_mirror_planes_and_counts_whole_records_as_done(
    local_sweep, tmp_path
):
    # both GOOD cells have a mirror plane (BCC: z = L/2 and x = L/2): solved on half the cell
    whole = _records(local_sweep[0])
    out = tmp_path / "half"
    s = Sweep(out, GOOD, resolution=RES, clearance=CLEARANCE, progress=False, symmetry=True).run()
    assert (s.done, s.skipped) == (2, 0) and s.settings["symmetry"] is True
    half = _records(out)
    assert [half[c.case_id]["mirror"] for c in GOOD] == ["z", "x"]
    # what --status expects of a run (its time estimate), from the coordinates alone
    sweep = Sweep(out, GOOD, resolution=RES, symmetry=True)
    assert [sweep._planes_of(c) for c in GOOD] == ["z", "x"]
    assert Sweep(out, GOOD, resolution=RES)._planes_of(GOOD[0]) == "none"
    assert all(whole[c.case_id]["mirror"] == "none" for c in GOOD)
    for c in GOOD:
        h, w = half[c.case_id], whole[c.case_id]
        assert h["n_cells"] < 0.7 * w["n_cells"]  # half the domain, meshed alike
        # the same physics on another mesh: agree to the coarse meshes' discretisation error
        assert h["fem_drag"] == pytest.approx(w["fem_drag"], rel=0.01)  # measured 0.2-0.3 %
        assert h["porosity_mesh"] == pytest.approx(w["porosity_mesh"], abs=2e-4)
        assert h["balance_error_variational"] < 1e-4
        # the reflection cancels the force across the plane exactly (a sphere centred on it)
        assert abs(h[{"x": "fem_fx", "z": "fem_fz"}[h["mirror"]]]) <= 1e-12 * abs(h["fem_fy"])
    # a way of solving, not a dataset setting: either kind of record counts as done
    both = tmp_path / "whole"
    shutil.copytree(local_sweep[0], both)
    again = Sweep(
        both, [*GOOD, BAD], resolution=RES, clearance=CLEARANCE, progress=False, symmetry=True
    ).run()
    assert (again.done, again.skipped, again.skipped_failed) == (0, 2, 1)
    assert Sweep(out, GOOD, resolution=RES, clearance=CLEARANCE).status().complete
    rows = read_dataset_csv(consolidate(out, out / "d.csv").csv)
    assert [r["mirror"] for r in rows] == [half[r["case_id"]]["mirror"] for r in rows]
    with pytest.raises(ValueError, match="symmetry=True needs mode='cell'"):
        Sweep(out, GOOD, resolution=RES, mode="periodic", symmetry=True)
    with pytest.raises(ValueError, match="pass symmetry=True to the sweep"):
        Sweep(out, GOOD, resolution=RES, stokes_kw={"symmetry": True})


@pytest.mark.fem
def test_cli_symmetry_reaches_the_solve(tmp_path):
    src = cases_csv(tmp_path / "c.csv", GOOD[:1])
    r = run_cli(
        "--cases", src, "--resolution", RES, "--symmetry", "--out", tmp_path / "d", "--json"
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["settings"]["symmetry"] is True
    (rec,) = _records(tmp_path / "d").values()
    assert rec["mirror"] == "z" and rec["status"] == "ok"


@pytest.mark.fem
def test_a_reflected_record_matches_an_independent_solve_of_its_cell(tmp_path):
    # GOOD[0] lies on z = L/2, its image on x = L/2: both solved on half a cell
    a = GOOD[0]
    orbit = [a, *(_image(a, t) for t in ("xz", "y", "xz+y"))]
    kw = dict(resolution=RES, clearance=CLEARANCE, progress=False, symmetry=True)
    out = tmp_path / "r"
    s = Sweep(out, orbit, reflect=True, **kw).run()
    assert (s.done, s.reflected, s.complete) == (1, 3, True)
    recs = _records(out)
    ra = recs[a.case_id]
    assert not ra.get("reflected_from") and ra["mirror"] == "z"
    # each map is a symmetry of the problem: an image's own solve (another mesh) agrees
    Sweep(tmp_path / "own", orbit[1:3], **kw).run()
    owns = _records(tmp_path / "own")
    for b, mirror in zip(orbit[1:3], ("x", "z"), strict=True):
        rb, own = recs[b.case_id], owns[b.case_id]
        assert rb["reflected_from"] == a.case_id and rb["mirror"] == own["mirror"] == mirror
        # coarse meshes of two halves: measured 0.6 % (xz) and 0.3 % (y) apart in the drag,
        # at most 0.6 % of |F| in a component
        assert rb["fem_drag"] == pytest.approx(own["fem_drag"], rel=0.02), b.case_id
        size = math.hypot(own["fem_fx"], own["fem_fy"], own["fem_fz"])
        for k in ("fem_fx", "fem_fy", "fem_fz"):  # the transverse forces mapped
            assert abs(rb[k] - own[k]) <= 0.03 * size, (b.case_id, k)
        assert rb["porosity_mesh"] == pytest.approx(own["porosity_mesh"], abs=2e-4)
    size = math.hypot(ra["fem_fx"], ra["fem_fy"], ra["fem_fz"])
    assert abs(ra["fem_fz"]) <= 1e-12 * size  # centred on z = L/2: so is its y image
    assert abs(recs[orbit[1].case_id]["fem_fx"]) <= 1e-12 * size  # and the xz one on x = L/2
    rows = {r["case_id"]: r for r in read_dataset_csv(consolidate(out, out / "d.csv").csv)}
    assert [(rows[o.case_id]["reflected_from"], rows[o.case_id]["reflection"]) for o in orbit] == [
        ("", ""),
        (a.case_id, "xz"),
        (a.case_id, "y"),
        (a.case_id, "xz+y"),
    ]


@pytest.mark.fem
def test_failed_case_is_recorded_and_retry_failed_reruns_it(local_sweep, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(local_sweep[0], out)
    # pretend GOOD[0] failed in an earlier run (e.g. a transient crash)
    path = out / "records" / f"{GOOD[0].case_id}.json"
    rec = read_record(path)
    rec.update(status="failed", error="RuntimeError: injected", fem_drag=None)
    write_record(out / "records", rec)
    csv_in = cases_csv(tmp_path / "c.csv", [*GOOD, BAD])
    r = run_cli("--cases", csv_in, "--out", out, "--resolution", RES, "--json")
    assert r.returncode == 1, r.stderr  # some cases failed
    s = json.loads(r.stdout)
    assert (s["done"], s["failed"], s["skipped"], s["skipped_failed"]) == (0, 0, 1, 2)
    assert read_record(path)["error"] == "RuntimeError: injected"  # not re-run
    r = run_cli(
        "--cases",
        csv_in,
        "--out",
        out,
        "--resolution",
        RES,
        "--retry-failed",
        "--json",
        "--csv",
        tmp_path / "all.csv",
    )
    assert r.returncode == 1, r.stderr
    s = json.loads(r.stdout)
    assert (s["done"], s["failed"], s["skipped"], s["skipped_failed"]) == (1, 1, 1, 0)
    assert s["failed_cases"] == [BAD.case_id]
    again = read_record(path)
    assert again["status"] == "ok"
    assert again["fem_drag"] == _records(local_sweep[0])[GOOD[0].case_id]["fem_drag"]
    bad = read_record(out / "records" / f"{BAD.case_id}.json")
    assert bad["started"] > _records(local_sweep[0])[BAD.case_id]["started"]  # re-run
    rows = read_dataset_csv(tmp_path / "all.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "failed"]


def _alive_in_group(pgid: int) -> list[int]:
    """Processes of a process group that are alive (not zombies), from /proc."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d.name))
    return out


@pytest.mark.fem
def test_worker_crash_and_task_error_are_recorded(tmp_path, monkeypatch):
    from dragnet.dataset._worker import FAULT_ENV

    out = tmp_path / "ds"
    monkeypatch.setenv(FAULT_ENV, f"crash:{GOOD[1].case_id}")
    # the crash comes first: the next case is queued in the pool when it breaks
    s = Sweep(
        out, [GOOD[1], GOOD[0], BAD], resolution=RES, workers=1, clearance=CLEARANCE, progress=False
    ).run()
    assert (s.done, s.failed) == (1, 2)
    recs = _records(out)
    assert "WorkerDied" in recs[GOOD[1].case_id]["error"]
    assert recs[GOOD[0].case_id]["status"] == "ok"  # lost with the pool, then re-run alone
    log = (out / "sweep.log").read_text()
    assert "a worker process died" in log and GOOD[0].case_id in log.split("died")[1]
    monkeypatch.setenv(FAULT_ENV, f"raise:{GOOD[1].case_id}")
    s = Sweep(
        out, [BAD, *GOOD], resolution=RES, clearance=CLEARANCE, retry_failed=True, progress=False
    ).run()
    assert (s.done, s.failed, s.skipped) == (0, 2, 1)
    assert "injected failure" in read_record(out / "records" / f"{GOOD[1].case_id}.json")["error"]


@pytest.mark.fem
def test_kill9_then_resume_gives_a_complete_csv(tmp_path):
    out = tmp_path / "ds"
    args = ["--cases", cases_csv(tmp_path / "c.csv", GOOD), "--out", out, "--resolution", RES]
    with _sweep_with_a_record(args, out) as p:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        # the worker dies with the sweep (PR_SET_PDEATHSIG): no orphan keeps solving
        _assert_no_orphans(p)
        n_before = len(list((out / "records").glob("*.json")))
        assert n_before in (1, 2)
        r = run_cli(*args, "--workers", "1", "--json", "--csv", tmp_path / "out.csv")
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert s["skipped"] == n_before and s["done"] == 2 - n_before and s["complete"]
        rows = read_dataset_csv(tmp_path / "out.csv")
        assert sorted(r["case_id"] for r in rows) == sorted(c.case_id for c in GOOD)
        assert all(r["status"] == "ok" for r in rows)


@pytest.mark.fem
def test_sigterm_stops_a_sweep_like_ctrl_c(tmp_path):
    # a sweep started in the background by a script ignores SIGINT: `kill PID` (SIGTERM) must
    # stop it cleanly: exit 130, workers stopped, the records written so far valid
    from dragnet.dataset import scan_records

    out = tmp_path / "ds"
    args = ["--cases", cases_csv(tmp_path / "c.csv", GOOD), "--out", out, "--resolution", RES]
    with _sweep_with_a_record(args, out, stderr=subprocess.PIPE) as p:
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130, err
        assert "interrupted" in err
        _assert_no_orphans(p)
        good, bad = scan_records(out)
        assert not bad and 1 <= len(good) <= 2
        assert "sweep interrupted (KeyboardInterrupt)" in (out / "sweep.log").read_text()


@contextlib.contextmanager
def _sweep_with_a_record(args, out, stderr=subprocess.DEVNULL):
    """A ``dragnet generate`` process (one worker, own session) once it wrote a record."""
    p = subprocess.Popen(
        dragnet_cmd() + ["generate", *map(str, args), "--workers", "1"],
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not list(out.glob("records/*.json")):
            assert p.poll() is None, "the sweep ended before its first record"
            assert time.monotonic() < deadline, "no record after 300 s"
            time.sleep(0.2)
        yield p
    finally:
        if p.poll() is None:
            p.kill()
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _assert_no_orphans(p):
    deadline = time.monotonic() + 20
    while _alive_in_group(p.pid):
        assert time.monotonic() < deadline, f"orphans: {_alive_in_group(p.pid)}"
        time.sleep(0.2)


@pytest.mark.fem
@pytest.mark.mpi
def test_mpi_executor_matches_local(local_sweep, tmp_path, mpirun):
    out = tmp_path / "ds"
    csv_in = cases_csv(tmp_path / "c.csv", GOOD)
    r = mpirun(
        3,
        [
            "-m",
            "mpi4py.futures",
            "-m",
            "dragnet",
            "generate",
            "--cases",
            str(csv_in),
            "--out",
            str(out),
            "--resolution",
            RES,
            "--executor",
            "mpi",
            "--json",
            "--csv",
            str(tmp_path / "mpi.csv"),
        ],
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["done"] == 2 and s["settings"]["workers"] == 2 and s["complete"]
    mpi, local = _records(out), _records(local_sweep[0])
    for c in GOOD:
        assert {k: mpi[c.case_id][k] for k in PHYSICS} == {k: local[c.case_id][k] for k in PHYSICS}
    assert len(read_dataset_csv(tmp_path / "mpi.csv")) == 2


def test_pool_broken_at_submit_runs_every_case_once(tmp_path):
    # A pool that breaks while a case is being submitted (a worker killed between two cases):
    # the results in flight count, the case being submitted goes back to the queue, and no
    # case is run twice (the executor is a stand-in: no FEM).
    from concurrent.futures import BrokenExecutor, Future

    runs = []

    class Pool:
        def __init__(self, accept):
            self.accept = accept

        def submit(self, fn, task):
            if self.accept == 0:
                raise BrokenExecutor("a worker died")
            self.accept -= 1
            cid = task[0]["case_id"]
            runs.append(cid)
            fut = Future()
            fut.set_result({"case_id": cid, "status": "ok"})
            return fut

    class Pools:
        workers, can_isolate = 2, True

        def __init__(self):
            self.accepts = [1]  # the first pool takes one case, then breaks

        @contextlib.contextmanager
        def pool(self, n):
            yield Pool(self.accepts.pop(0) if self.accepts else 10**6)

    cases = [*GOOD, BAD]
    got = []
    sweep = Sweep(tmp_path / "ds", cases, resolution=RES, clearance=CLEARANCE, progress=False)
    sweep._execute(Pools(), cases, got.append)
    ids = [c.case_id for c in cases]
    assert sorted(runs) == sorted(ids)
    assert sorted(r["case_id"] for r in got) == sorted(ids)


@pytest.mark.parametrize(
    ("stokes_kw", "match"),
    [({"dp": 0.0}, "dp must be a nonzero"), ({"dpp": 1.0}, r"\['dpp'\] are not StokesParams")],
)
def test_sweep_rejects_bad_stokes_settings_before_solving(tmp_path, stokes_kw, match):
    with pytest.raises(ValueError, match=match):
        Sweep(tmp_path / "ds", GOOD, resolution=RES, stokes_kw=stokes_kw)
    assert not (tmp_path / "ds").exists()
