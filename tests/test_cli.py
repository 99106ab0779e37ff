"""The ``dragnet`` command line, run as users run it: the venv's script in a subprocess."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import dragnet
from dragnet.cli import COMMANDS

SC_ARGS = ["--packing", "SC", "--d", "0.001", "--pos", "0.005", "0.005", "0.005"]


def dragnet_cmd() -> list[str]:
    """The ``dragnet`` script next to this interpreter (the venv's), else ``python -m dragnet``."""
    exe = Path(sys.executable).with_name("dragnet")  # no resolve(): keep the venv's bin/
    if exe.is_file() and os.access(exe, os.X_OK):
        return [str(exe)]
    return [sys.executable, "-m", "dragnet"]


def run(*args, timeout=300) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run(
        dragnet_cmd() + list(args), capture_output=True, text=True, timeout=timeout, env=env
    )


def test_uses_the_venv_script():
    venv_script = Path(sys.executable).with_name("dragnet")
    if sys.prefix == sys.base_prefix:
        pytest.skip("not running in a venv")
    assert venv_script.is_file(), "dragnet script missing: run ./run setup"


@pytest.mark.fem
def test_mesh_json():
    r = run("mesh", *SC_ARGS, "--resolution", "coarse", "--json")
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)  # stdout is exactly one JSON document
    assert isinstance(rec, dict)
    for key in (
        "packing",
        "d",
        "pos",
        "porosity_analytic",
        "porosity_design",
        "porosity_mesh",
        "porosity_geometry",
        "physical_groups",
        "mesh",
        "cgm_v",
        "cgm_s",
        "d_over_D",
        "offsets",
    ):
        assert key in rec, key
    assert rec["packing"] == "SC" and rec["d"] == 0.001 and rec["pos"] == [0.005] * 3
    assert rec["porosity_mesh"] == pytest.approx(
        rec["porosity_analytic"], rel=5e-3
    )  # "coarse": 1.3 mm elements on the large spheres
    assert rec["porosity_geometry"] == pytest.approx(rec["porosity_analytic"], rel=1e-6)
    # the small sphere is solid: the design porosity is the skeleton's minus its share
    assert rec["porosity_design"] < 1 - 3.14159 / 6
    groups = rec["physical_groups"]
    assert "small" in groups and "inlet" in groups and "outlet" in groups and "fluid" in groups
    assert len(set(groups.values())) == len(groups)
    m = rec["mesh"]
    for key in (
        "n_nodes",
        "n_cells",
        "order",
        "h_min",
        "h_max",
        "quality_min",
        "quality_mean",
        "fluid_volume",
        "geometric_volume",
        "wall_time_s",
    ):
        assert key in m, key
    assert m["order"] == 2 and m["n_cells"] > 1000
    assert rec["porosity_mesh"] == pytest.approx(m["fluid_volume"] / 0.01**3, rel=1e-12)
    assert rec["d_over_D"] == pytest.approx(0.2)
    assert 0 < rec["cgm_v"] < rec["cgm_s"] < 1
    # the centre of the SC cell is (2.5, 2.5, 2.5) mm from the nearest sphere centre
    assert [abs(rec["offsets"][k]) for k in ("dx", "dy", "dz")] == pytest.approx([0.0025] * 3)


@pytest.mark.fem
def test_convergence_json_comes_from_the_levels():
    from dragnet.stokes import ConvergenceLevel, analyse_levels
    from dragnet.unitcells import RESOLUTIONS

    args = ["--packing", "BCC", "--d", "0.001", "--pos", "0.005", "0.001", "0.001"]
    r = run(
        "convergence",
        *args,
        "--base",
        "coarse",
        "--levels",
        "3",
        "--ratio",
        "1.25",
        "--coarsest",
        "1.25",
        "--json",
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert (rec["packing"], rec["mode"], rec["base"]) == ("BCC", "cell", "coarse")
    lv = rec["levels"]
    base = RESOLUTIONS["coarse"].scale  # the levels scale the base's own scale
    assert [x["scale"] for x in lv] == pytest.approx([1.25 * base, base, 0.8 * base])
    cells = [x["n_cells"] for x in lv]
    assert cells[0] < cells[1] < cells[2]
    # effective ratios from the cell counts (not the nominal 1.25)
    assert rec["effective_ratios"] == pytest.approx(
        [(cells[1] / cells[0]) ** (1 / 3), (cells[2] / cells[1]) ** (1 / 3)]
    )
    # the estimates are those of the solved drags, and the drags converge: the levels agree
    # to a few per cent and the extrapolation stays near the finest
    st = analyse_levels([ConvergenceLevel(**x) for x in lv])
    assert rec["extrapolated"] == pytest.approx(st.extrapolated, rel=1e-12)
    assert rec["order_used"] == pytest.approx(st.order_used) and rec["behaviour"] == st.behaviour
    for x, y in zip(lv, st.levels, strict=True):
        assert x["error_estimate"] == pytest.approx(y.error_estimate, rel=1e-9)
        assert x["gci"] == pytest.approx(rec["safety_factor"] * x["error_estimate"], rel=1e-9)
        assert 0 < x["balance_error"] < 0.05
    drags = [x["drag"] for x in lv]
    assert max(drags) / min(drags) - 1 < 0.05
    assert abs(rec["extrapolated"] / drags[-1] - 1) < 0.05


@pytest.mark.fem
@pytest.mark.slow
def test_demo_runs_the_chain(tmp_path):
    # the main job at its smallest: 12 FEM cases -> dataset -> network -> predict_drag
    r = run("demo", "--cases", "4", "--out", str(tmp_path), "--json", timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    assert s["dataset"]["ok"] == s["dataset"]["cases"] == 12
    assert s["training"]["rows"] == 12
    p = s["predict_drag"]
    for k in ("demo_model", "shipped_model"):
        m = p[k]
        assert m["n_network"] + m["n_out_of_range"] == p["fines"]
        assert m["total_fines_drag_N"] > 0  # along -grad p, i.e. +y
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert (tmp_path / "model.npz").is_file() and (tmp_path / "dataset.csv").is_file()


@pytest.mark.parametrize(
    "args, needle",
    [
        (
            ["mesh", "--packing", "SC", "--d", "-1", "--pos", "0.005", "0.005", "0.005"],
            "diameter=-1.0 must be a finite number > 0",
        ),
        (
            ["mesh", "--packing", "SC", "--d", "0.003", "--pos", "0.0075", "0.0075", "0.0075"],
            "overlaps large sphere 'sc_111'",
        ),
        (
            ["mesh", "--packing", "SC", "--d", "0.001", "--pos", "0.005", "0.02", "0.005"],
            "y=0.02 m is outside the cell, allowed (0, 0.01)",
        ),
        (["mesh", "--packing", "HCP", "--no-small"], "packing='HCP'"),
        (
            ["mesh", "--packing", "SC", "--no-small", "--skeleton-radius", "0.003"],
            "allowed range (0, 0.0025]",
        ),
        (["mesh", "--packing", "SC", "--d", "0.001"], "--d and --pos are required"),
        (["mesh", *SC_ARGS, "--resolution", "medium"], "invalid choice: 'medium'"),
        (["demo", "--cases", "2"], "--cases=2 must be >= 4"),
        # the face clearance defaults to half the clearance, as in 'dragnet generate'
        (
            [
                "mesh",
                "--packing",
                "SC",
                "--d",
                "1e-4",
                "--pos",
                "5.5e-5",
                "0.005",
                "0.005",
                "--clearance",
                "2e-5",
            ],
            "too close to face 'x0'",
        ),
        (["demo", "--seed", "-1"], "--seed=-1 must be in"),
        (
            ["generate", "--random", "2", "--packing", "SC", "--clearance", "-1", "--out", "x"],
            "--clearance=-1.0 must be a finite number >= 0 m",
        ),
        (["generate", "--random", "2", "--out", "x"], "--random needs --packing SC|BCC|FCC|all"),
    ],
    ids=[
        "negative-d",
        "overlap",
        "outside",
        "packing",
        "skeleton-radius",
        "missing-pos",
        "resolution",
        "demo-cases",
        "face-clearance",
        "demo-seed",
        "generate-clearance",
        "random-packing",
    ],
)
def test_bad_input_exits_2_with_one_line(args, needle):
    r = run(*args)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert lines[0].startswith("dragnet")


@pytest.mark.parametrize("args", [[], *([c.lstrip("_")] for c in COMMANDS)])
def test_help(args):
    r = run(*args, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: dragnet" + (f" {args[0]}" if args else ""))
    if not args:
        assert all(c.lstrip("_") in r.stdout for c in COMMANDS)
    if args == ["mesh"]:
        assert "--packing" in r.stdout and "--resolution" in r.stdout and "--json" in r.stdout


def test_version():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"dragnet {dragnet.__version__}"


def test_main_in_process(capsys):
    from dragnet.cli import main

    assert main(["mesh", *SC_ARGS[:3], "-1", *SC_ARGS[4:]]) == 2
    err = capsys.readouterr().err
    assert "diameter=-1.0" in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as e:
        main([])
    assert e.value.code == 2


def test_imports_are_light():
    code = (
        "import sys, dragnet, dragnet.unitcells, dragnet.cgm, dragnet.cli; "
        "dragnet.cli.build_parser(); "
        "heavy = [m for m in ('dolfinx', 'gmsh', 'torch', 'yade', 'ufl', 'ffcx', 'petsc4py', "
        "'mpi4py') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "", f"heavy modules imported: {r.stdout.strip()}"
