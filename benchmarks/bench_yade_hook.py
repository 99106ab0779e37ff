"""Share of a YADE DEM step taken by dragnet's drag hook (DragCoupling) at N fines, period k.

Scene: the suffusion column of ``examples/suffusion_column.py`` (fixed SC skeleton of 3 mm
spheres between walls, 0.3 mm fines at 5.7 % of the volume, E = 0.1 MPa, damping 0.3), made tall
enough for ``--fines`` fines. Each law runs in its own process (one YADE scene per process, one
OpenMP thread). The hook (PyRunner, first engine, ``iterPeriod=k``) is switched on and off
(``dead``) in alternating blocks of ``--block`` steps, so that both see the same evolving
packing; we report the wall time per DEM step with and without it and the hook's own time per
call (bulk read, law incl. binning + Kozeny–Carman + dolfinx Darcy, setPermF).

    share = (t_with − t_without) / t_with          (target <= 20 % at N = 1e4, k = 10)

measured in process CPU time (robust when other jobs share the cores) and in wall time.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_yade_hook.py \
        [--fines 10000] [--every 10] [--laws cgm_s network] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import importlib.util, json, math, sys, time
import numpy as np
law, n_fines, every, block, blocks, images = json.loads(sys.argv[1])
spec = importlib.util.spec_from_file_location("suff", sys.argv[2])
suff = importlib.util.module_from_spec(spec)
sys.modules["suff"] = suff
spec.loader.exec_module(suff)
from dragnet.coupling import MirrorImages, SeepageColumn
from dragnet.dem_hook.yade import DragCoupling, import_yade
y = import_yade(); O, u, w = y.O, y.utils, y.wrapper
base = suff.Config(nx=3, ny=3)  # frozen: the column is sized for n_fines, then rebuilt
vol_fine = math.pi / 6 * base.d**3
nz = max(2, math.ceil(n_fines * vol_fine / base.fines_fraction / (9 * base.D**3)))
cfg = suff.Config(nx=3, ny=3, nz=nz, fines_fraction=n_fines * vol_fine / (9 * nz * base.D**3))
L, H = 3 * cfg.D, cfg.nz * cfg.D
i, j, k = np.meshgrid(np.arange(3), np.arange(3), np.arange(cfg.nz), indexing="ij")
coarse = (np.column_stack([i.ravel(), j.ravel(), k.ravel()]) + 0.5) * cfg.D
fines = suff.place_fines(cfg, coarse, np.random.default_rng(0))
mat = O.materials.append(w.FrictMat(young=cfg.young, poisson=cfg.poisson, density=cfg.rho_s,
                                    frictionAngle=math.radians(cfg.friction_deg)))
O.bodies.append([u.wall(0.0, axis=0, material=mat), u.wall(L, axis=0, material=mat),
                 u.wall(0.0, axis=1, material=mat), u.wall(L, axis=1, material=mat)])
O.bodies.append([u.sphere(tuple(c), cfg.D / 2, fixed=True, material=mat) for c in coarse])
O.bodies.append([u.sphere(tuple(c), cfg.d / 2, material=mat) for c in fines])
O.engines = [
    w.ForceResetter(),
    w.InsertionSortCollider([w.Bo1_Sphere_Aabb(), w.Bo1_Wall_Aabb()]),
    w.InteractionLoop([w.Ig2_Sphere_Sphere_ScGeom(), w.Ig2_Wall_Sphere_ScGeom()],
                      [w.Ip2_FrictMat_FrictMat_FrictPhys()],
                      [w.Law2_ScGeom_FrictPhys_CundallStrack()]),
    w.NewtonIntegrator(gravity=(0, 0, -cfg.g), damping=cfg.damping),
]
O.dt = cfg.dt_safety * u.PWaveTimeStep()
col = SeepageColumn(np.linspace(0, H, 5), L * L, 0.0, H, rho_s=cfg.rho_s)
img = MirrorImages((0, 0), (L, L), margin=1.5 * cfg.D) if images else None
cp = DragCoupling(law, every=every, flow=col, images=img)
pd = {"wall": 0.0, "cpu": 0.0, "calls": 0}
if cp.forces._predict is not None:  # time predict_drag inside the law
    _inner = cp.forces._predict
    def _timed(*a, **k):
        t, c = time.perf_counter(), time.process_time()
        try:
            return _inner(*a, **k)
        finally:
            pd["wall"] += time.perf_counter() - t
            pd["cpu"] += time.process_time() - c
            pd["calls"] += 1
    cp.forces._predict = _timed
runner = cp.install()
for _ in range(2 * every):  # warm-up (dolfinx JIT is cached, first predict_drag, collider)
    O.step()
t_on, t_off, n_on, n_off = 0.0, 0.0, 0, 0
c_on, c_off = 0.0, 0.0
calls0 = dict(cp.stats)
pd0 = dict(pd)
for b in range(2 * blocks):
    on = b % 2 == 0
    runner.dead = not on
    t, c = time.perf_counter(), time.process_time()
    for _ in range(block):
        O.step()
    dt, dc = time.perf_counter() - t, time.process_time() - c
    if on:
        t_on += dt; c_on += dc; n_on += block
    else:
        t_off += dt; c_off += dc; n_off += block
st = {k: cp.stats[k] - calls0[k] for k in cp.stats}
c = max(st["calls"], 1)
print(json.dumps(dict(
    law=law, images=bool(images), n_fines=len(fines), n_coarse=len(coarse), every=every,
    steps_on=n_on, steps_off=n_off,
    step_with_ms=1e3 * t_on / n_on, step_without_ms=1e3 * t_off / n_off,
    share=(t_on / n_on - t_off / n_off) / (t_on / n_on),
    cpu_step_with_ms=1e3 * c_on / n_on, cpu_step_without_ms=1e3 * c_off / n_off,
    cpu_share=(c_on / n_on - c_off / n_off) / (c_on / n_on),
    hook_calls=st["calls"], hook_ms=1e3 * st["total"] / c, read_ms=1e3 * st["read"] / c,
    forces_ms=1e3 * st["forces"] / c, apply_ms=1e3 * st["apply"] / c,
    hook_share_of_k_steps=st["total"] / c / (st["total"] / c + every * t_off / n_off),
    hook_cpu_ms=1e3 * st["cpu"] / c,
    predict_ms=1e3 * (pd["wall"] - pd0["wall"]) / c,
    predict_cpu_ms=1e3 * (pd["cpu"] - pd0["cpu"]) / c,
    hook_cpu_share_of_k_steps=st["cpu"] / c / (st["cpu"] / c + every * c_off / n_off),
)))
"""


def run_one(law, n_fines, every, block, blocks, images):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    arg = json.dumps([law, n_fines, every, block, blocks, images])
    p = subprocess.run(
        [sys.executable, "-c", _CHILD, arg, str(ROOT / "examples" / "suffusion_column.py")],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    if p.returncode != 0:
        raise RuntimeError(f"{law}: child failed\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def kernel_name() -> str:
    """Which box-sum implementation ``predict_drag`` uses here (``DRAGNET_KERNEL``)."""
    from dragnet.dem_hook import _ckernel

    try:
        return "C kernel" if _ckernel.load() is not None else "numpy"
    except (RuntimeError, ValueError) as e:
        return f"unavailable ({e})"


def kernel_threads() -> str:
    """Threads of the C kernel here (``DRAGNET_THREADS`` or the usable cores)."""
    from dragnet.dem_hook import _ckernel

    try:
        return str(_ckernel.threads())
    except ValueError as e:
        return f"invalid ({e})"


def fmt(r) -> str:
    name = r["law"] + (" +images" if r["images"] else "")
    return (
        f"{name:16s} N={r['n_fines']:6d} k={r['every']:3d} CPU/step {r['cpu_step_without_ms']:5.2f}"
        f" -> {r['cpu_step_with_ms']:7.2f} ms with hook: share {100 * r['cpu_share']:5.1f} %"
        f"  (wall {r['step_without_ms']:6.2f} -> {r['step_with_ms']:7.2f} ms: "
        f"{100 * r['share']:5.1f} %) | hook "
        f"{r['hook_ms']:8.2f} ms/call (read {r['read_ms']:.2f}, law {r['forces_ms']:.2f}, "
        f"setPermF {r['apply_ms']:.2f}), CPU {r['hook_cpu_ms']:.2f} ms/call = "
        f"{100 * r['hook_cpu_share_of_k_steps']:5.1f} % of hook + k steps"
        + (
            f" | predict_drag {r['predict_ms']:.2f} ms/call, CPU {r['predict_cpu_ms']:.2f}"
            if r.get("predict_ms")
            else ""
        )
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fines", type=int, default=10_000)
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--laws", nargs="+", default=["cgm_s", "cgm_v", "network"])
    p.add_argument("--block", type=int, default=100, help="steps per on/off block (100)")
    p.add_argument("--blocks", type=int, default=3, help="on/off block pairs (3)")
    p.add_argument(
        "--network-blocks", type=int, default=1, help="block pairs for the network law (1)"
    )
    p.add_argument("--no-images", action="store_true", help="network without mirror images")
    p.add_argument("--out", help="also write the table to this file (command on line 1)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    lines = [
        "# OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_yade_hook.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        f"# {time.strftime('%Y-%m-%d')}, {platform.platform()}, {os.cpu_count()} cores, load "
        f"average {os.getloadavg()[0]:.1f} at the start; box sums: {kernel_name()}, "
        f"{kernel_threads()} kernel thread(s) (DRAGNET_THREADS)",
    ]
    recs = []
    for law in args.laws:
        variants = [False] if law != "network" else ([False] if args.no_images else [True, False])
        for images in variants:
            nb = args.network_blocks if law == "network" else args.blocks
            r = run_one(law, args.fines, args.every, args.block, nb, images)
            recs.append(r)
            lines.append(fmt(r))
            print(lines[-1], flush=True)
    lines.append(f"# load average {os.getloadavg()[0]:.1f} at the end")
    if args.json:
        print(json.dumps(recs))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
