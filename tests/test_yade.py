"""YADE coupling: every simulation runs in its own subprocess (one scene per process, and
``import yade`` prints on stdout and sets RTLD_GLOBAL)."""

import csv
import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
HAVE_YADE = importlib.util.find_spec("yade") is not None
needs_yade = pytest.mark.skipif(not HAVE_YADE, reason="yade is not importable (see ./run setup)")
ENV = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")


def run_py(args, timeout=600):
    p = subprocess.run(
        [sys.executable, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
        cwd=ROOT,
    )
    return p


def last_json(p):
    assert p.returncode == 0, p.stderr[-3000:] + p.stdout[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_importing_dem_hook_and_coupling_does_not_import_yade():
    code = (
        "import sys, dragnet, dragnet.dem_hook, dragnet.coupling, dragnet.dem_hook.yade;"
        "bad = [m for m in ('yade', 'dolfinx', 'torch') if m in sys.modules];"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    p = run_py(["-c", code])
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.yade
@needs_yade
def test_falling_sphere_reaches_stokes_terminal_velocity(tmp_path):
    p = run_py([EXAMPLES / "falling_sphere.py", "--json", "--plot", tmp_path / "v.png"])
    s = last_json(p)
    d, mu, g = 1e-4, 1e-3, 9.81
    vt = (2500 - 1000) * g * d**2 / (18 * mu)
    assert s["terminal_velocity_analytic"] == pytest.approx(vt, rel=1e-14)
    assert s["relative_error"] < 1e-3  # the requirement
    assert s["relative_error"] < 1e-6  # what a stable run reaches (SPEC §5)
    assert s["dt"] < 0.05 * s["relaxation_time"]
    # the leapfrog with the previous velocity is explicit Euler of dv/dt = g' - v/tau
    assert s["max_deviation_from_euler"] < 1e-9
    assert s["lateral_velocity"] == 0
    assert (tmp_path / "v.png").stat().st_size > 0


@pytest.mark.yade
@needs_yade
def test_drag_coupling_adapter(tmp_path):
    """Neutral buoyancy, every-k updates, permanent forces, custom laws and erasure."""
    script = tmp_path / "adapter.py"
    script.write_text(
        textwrap.dedent(
            """
            import json, numpy as np
            from dragnet.dem_hook.yade import DragCoupling, import_yade
            y = import_yade(); O, u, w = y.O, y.utils, y.wrapper
            m_w = O.materials.append(w.FrictMat(density=1000.0, young=1e7))
            m_s = O.materials.append(w.FrictMat(density=2500.0, young=1e7))
            a = O.bodies.append(u.sphere((0, 0, 0), 1e-4, material=m_w))  # neutrally buoyant
            b = O.bodies.append(u.sphere((1, 0, 0), 1e-4, material=m_s))
            c = O.bodies.append(u.sphere((2, 0, 0), 1e-4, material=m_s, fixed=True))
            O.engines = [w.ForceResetter(), w.NewtonIntegrator(gravity=(0, 0, -9.81), damping=0)]
            O.dt = 1e-5
            calls = []
            def law(ctx):
                calls.append(O.iter)
                f = np.zeros((len(ctx.dynamic), 3)); f[:, 0] = 1e-9
                return f
            cp = DragCoupling(law, every=3)
            r = cp.install()
            for _ in range(10):
                O.step()
            out = {
                "calls": calls, "runner": [r.iterPeriod, r.initRun],
                "first": type(O.engines[0]).__name__,
                "dyn": cp.dynamic_ids.tolist(), "spheres": cp.sphere_ids.tolist(),
                "va": list(O.bodies[a].state.vel), "vb": list(O.bodies[b].state.vel),
                "permF_b": list(O.forces.permF(b)), "stats_calls": cp.stats["calls"],
                "read_axes": list(cp.read_axes), "pos": cp.last_positions.tolist(),
            }
            cp.erase([b])
            O.step(); O.step(); O.step()
            out["dyn_after"] = cp.dynamic_ids.tolist()
            out["erased"] = list(cp.erased)
            out["last_forces_shape"] = list(cp.last_forces.shape)
            # behind the adapter's back: one body erased, one appended (the same count)
            O.bodies.erase(c)
            d = O.bodies.append(u.sphere((3, 0, 0), 1e-4, material=m_s))
            O.step(); O.step(); O.step()
            out["spheres_swapped"] = cp.sphere_ids.tolist()
            out["permF_d"] = list(O.forces.permF(d))
            out["pos_d"] = cp.last_positions[-1].tolist()
            try:
                cp.erase([d, -1, 99, c])
                out["erase_err"] = ""
            except ValueError as e:
                out["erase_err"] = str(e)
            out["dyn_erased"] = cp.dynamic_ids.tolist()
            out["live"] = [bb.id for bb in O.bodies]
            try:  # a mask is not ids: int(True) would be body 1
                cp.erase(np.array([True, False]))
                out["mask_err"] = ""
            except ValueError as e:
                out["mask_err"] = str(e)
            out["live_after_mask"] = [bb.id for bb in O.bodies]
            cp.uninstall()
            out["n_engines"] = len(O.engines)
            out["t"] = O.time
            from dragnet.coupling import FluidForces
            ff = FluidForces("cgm_s", buoyancy=False)
            out["ff_same"] = DragCoupling(ff, every=5).forces is ff
            try:
                DragCoupling(ff, mu=1e-3)
                out["ff_err"] = ""
            except TypeError as e:
                out["ff_err"] = str(e)
            print(json.dumps(out))
            """
        )
    )
    s = last_json(run_py([script]))
    assert s["calls"] == [0, 3, 6, 9, 12, 15]  # initRun runs iteration 0, then every 3
    assert s["runner"] == [3, True] and s["first"] == "PyRunner"
    assert s["dyn"] == [0, 1] and s["spheres"] == [0, 1, 2]
    t = 10 * 1e-5
    m_a = 1000 * 4 / 3 * math.pi * 1e-12
    m_b = 2.5 * m_a
    # neutral buoyancy: no vertical motion; the 1 nN custom force acts from step 0 on
    assert s["va"][2] == pytest.approx(0, abs=1e-15)
    assert s["va"][0] == pytest.approx(1e-9 / m_a * t, rel=1e-9)
    assert s["vb"][2] == pytest.approx(-9.81 * 1.5 / 2.5 * t, rel=1e-9)
    buoy = 1000 * 9.81 * 4 / 3 * math.pi * 1e-12
    assert s["permF_b"] == pytest.approx([1e-9, 0, buoy], rel=1e-12)
    # b's permanent force carries the 1 nN along x too (its mass is 2.5 m_a)
    assert s["vb"][0] == pytest.approx(1e-9 / m_b * t, rel=1e-9)
    assert s["stats_calls"] == 4
    assert s["read_axes"] == [0, 1, 2] and s["pos"][2] == [2, 0, 0]
    assert s["dyn_after"] == [0] and s["erased"] == [1] and s["last_forces_shape"] == [1, 3]
    # an erase plus an append keep the count; the adapter notices and forces the new body
    assert s["spheres_swapped"] == [0, 3] and s["pos_d"] == pytest.approx([3, 0, 0], abs=1e-6)
    assert s["permF_d"][0] == pytest.approx(1e-9, rel=1e-12)
    # ids that are not live bodies are named (YADE itself segfaults on erase(-1)); d is erased
    assert s["erase_err"] == "cannot erase bodies [-1, 99, 2]: no such bodies in the scene"
    assert s["dyn_erased"] == [0] and s["live"] == [0]
    assert "integer body ids, got bool" in s["mask_err"] and s["live_after_mask"] == [0]
    assert s["n_engines"] == 2
    assert s["ff_same"] and "FluidForces arguments ['mu']" in s["ff_err"]


def _suffusion(tmp_path, law, *extra, duration="0.05"):
    out = tmp_path / law
    args = [EXAMPLES / "suffusion_column.py", "--demo", "--law", law, "--duration", duration]
    p = run_py([*args, *extra, "--out", out, "--json"], timeout=900)
    return last_json(p), out


def _check_suffusion(s, out, min_rows=5):
    n0 = s["n_fines_initial"]
    assert n0 > 1000
    assert s["count_balance"] == 0
    assert s["eroded_count"] + s["remaining_count"] == n0
    # "remaining" means still in the column, not lost through a wall or the top
    assert s["remaining_in_domain"] == s["remaining_count"]
    assert s["mass_balance_rel"] == 0  # one fsum over eroded + remaining fines
    assert s["eroded_mass_kg"] + s["remaining_mass_kg"] == pytest.approx(
        s["initial_mass_kg"], rel=1e-12
    )
    assert 0 < s["eroded_count"] < n0  # fines move and some leave through the outlet
    n_sk = s["skeleton_porosity"]
    for n in s["porosity_initial"] + s["porosity_final"]:
        assert 0 < n < 1 and n <= n_sk + 1e-12
    # the top cell loses fines first: its porosity rises
    assert s["porosity_final"][-1] > s["porosity_initial"][-1]
    csv_path, png = Path(s["csv"]), Path(s["png"])
    assert csv_path.parent == out and png.stat().st_size > 1000
    with open(csv_path) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == s["rows"] >= min_rows
    m = len(s["z_edges"]) - 1
    prev = 0
    for r in rows:
        assert int(r["eroded_count"]) + int(r["remaining_count"]) == n0
        assert int(r["eroded_count"]) >= prev
        prev = int(r["eroded_count"])
        for c in range(m):
            assert 0 < float(r[f"porosity_cell{c}"]) < 1
    assert int(rows[-1]["eroded_count"]) <= s["eroded_count"]


@pytest.mark.yade
@pytest.mark.fem  # the column's Darcy solve is dolfinx
@needs_yade
def test_suffusion_demo_cgm_s_conserves_mass(tmp_path):
    s, out = _suffusion(tmp_path, "cgm_s")
    _check_suffusion(s, out)
    assert s["law"] == "cgm_s"
    # downward seepage: cells with more fines carry more head loss (K lower)
    hg = s["head_gradient_final"]
    assert hg[-1] < hg[0]


@pytest.mark.yade
@pytest.mark.fem
@pytest.mark.slow
@needs_yade
def test_suffusion_demo_network_law(tmp_path):
    # the shipped model is part of the package: a missing or broken one fails here
    # predict_drag costs ~1 s per update here (3.5k fines, mirror images): update every 200
    s, out = _suffusion(tmp_path, "network", "--every", "200", duration="0.012")
    _check_suffusion(s, out, min_rows=2)
    assert s["law"] == "network"
