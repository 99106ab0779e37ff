"""Chapter 3's falling sphere in YADE with dragnet's Stokes drag and buoyancy.

A sphere (d = 0.1 mm, ρ_s = 2500 kg/m³) is released at rest in still water (ρ_w = 1000 kg/m³,
μ = 1e-3 Pa·s, g = 9.81 m/s²). YADE's NewtonIntegrator applies gravity (damping = 0: its
default 0.2 would remove 20 % of the unbalanced force and corrupt the test); the
:class:`dragnet.dem_hook.yade.DragCoupling` with the ``"stokes"`` law applies the drag
3πμd(u_f − v) and the buoyancy ρ_w V g every step (``every=1``: the drag depends on the
velocity). The sphere relaxes to the terminal velocity

    v_t = (ρ_s − ρ_w) g d² / (18 μ)  (= 8.175e-3 m/s)

with the relaxation time τ = ρ_s d² / (18 μ) (= 1.39 ms). YADE's leapfrog with a drag from the
previous half-step velocity is explicit Euler on dv/dt = g' − v/τ: stable for dt < 2τ, with the
exact fixed point v_t; the default dt = τ/100 and 30 τ of simulated time leave an error of
e^-30 ≈ 1e-13 (the study reports 0.0027 % with its COMSOL–YADE coupling).

    .venv/bin/python examples/falling_sphere.py --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time


def run(args) -> dict:
    import numpy as np

    from dragnet.dem_hook.yade import DragCoupling, import_yade

    yade = import_yade()
    O, utils, w = yade.O, yade.utils, yade.wrapper  # noqa: E741 - YADE's name

    d, rho_s, rho_w, mu, g = args.d, args.rho_s, args.rho_w, args.mu, args.g
    tau = rho_s * d**2 / (18 * mu)
    v_t = (rho_s - rho_w) * g * d**2 / (18 * mu)
    dt = args.dt_factor * tau
    n_steps = math.ceil(args.duration * tau / dt)

    mat = O.materials.append(w.FrictMat(density=rho_s, young=1e7, poisson=0.3))
    sid = O.bodies.append(utils.sphere((0.0, 0.0, 0.0), d / 2, material=mat))
    O.engines = [w.ForceResetter(), w.NewtonIntegrator(gravity=(0.0, 0.0, -g), damping=0.0)]
    O.dt = dt
    coupling = DragCoupling("stokes", every=1, rho_w=rho_w, mu=mu)
    coupling.install()

    n_rec = max(1, min(args.samples, n_steps))
    chunk = max(1, n_steps // n_rec)
    t_hist, v_hist = [0.0], [0.0]
    t0 = time.perf_counter()
    done = 0
    while done < n_steps:
        m = min(chunk, n_steps - done)
        for _ in range(m):  # O.step(): O.run(m, True) costs ~40 ms per call
            O.step()
        done += m
        t_hist.append(O.time)
        v_hist.append(-O.bodies[sid].state.vel[2])
    wall = time.perf_counter() - t0

    t_hist, v_hist = np.array(t_hist), np.array(v_hist)
    v_end = float(v_hist[-1])
    rel = abs(v_end - v_t) / v_t
    # explicit Euler of the same ODE: what the leapfrog must reproduce step by step
    n_of_t = np.rint(t_hist / dt)
    v_euler = v_t * (1.0 - (1.0 - dt / tau) ** n_of_t)
    v_exact = v_t * (1.0 - np.exp(-t_hist / tau))
    vel = O.bodies[sid].state.vel
    summary = {
        "law": "stokes",
        "d": d,
        "rho_s": rho_s,
        "rho_w": rho_w,
        "mu": mu,
        "g": g,
        "relaxation_time": tau,
        "dt": dt,
        "steps": n_steps,
        "simulated_time": float(O.time),
        "terminal_velocity_analytic": v_t,
        "terminal_velocity_yade": v_end,
        "relative_error": rel,
        "lateral_velocity": float(math.hypot(vel[0], vel[1])),
        "max_deviation_from_euler": float(np.max(np.abs(v_hist - v_euler)) / v_t),
        "max_deviation_from_exp": float(np.max(np.abs(v_hist - v_exact)) / v_t),
        "yade_version": getattr(yade, "__version__", None) or _yade_version(yade),
        "wall_time": wall,
        "hook_time": coupling.stats["total"],
        "hook_calls": coupling.stats["calls"],
    }
    if args.plot:
        _plot(args.plot, t_hist, v_hist, v_exact, v_t, tau)
    return summary


def _yade_version(yade):
    try:
        return str(yade.config.version)
    except AttributeError:
        return None


def _plot(path, t, v, v_exact, v_t, tau):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dragnet._io import save_figure

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(t * 1e3, v * 1e3, "o", ms=3, label="YADE + dragnet Stokes law")
    ax.plot(t * 1e3, v_exact * 1e3, "-", lw=1, label=r"$v_t(1-e^{-t/\tau})$")
    ax.axhline(v_t * 1e3, color="k", lw=0.5, ls="--")
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("fall velocity [mm/s]")
    ax.set_title(f"falling sphere, τ = {tau * 1e3:.3g} ms")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--d", type=float, default=1e-4, help="sphere diameter [m] (1e-4)")
    p.add_argument("--rho-s", type=float, default=2500.0, help="sphere density [kg/m³]")
    p.add_argument("--rho-w", type=float, default=1000.0, help="water density [kg/m³]")
    p.add_argument("--mu", type=float, default=1e-3, help="water viscosity [Pa·s]")
    p.add_argument("--g", type=float, default=9.81, help="gravity [m/s²]")
    p.add_argument("--dt-factor", type=float, default=0.01, help="dt / τ (0.01; < 2 is stable)")
    p.add_argument("--duration", type=float, default=30.0, help="simulated time / τ (30)")
    p.add_argument("--samples", type=int, default=60, help="velocity samples recorded (60)")
    p.add_argument("--plot", help="write the velocity history to this PNG")
    p.add_argument("--tol", type=float, default=1e-3, help="exit 1 if the error exceeds this")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = p.parse_args(argv)
    checks = [
        ("--d", args.d > 0, "> 0 m"),
        ("--rho-s", args.rho_s > args.rho_w, "> --rho-w (the sphere must sink)"),
        ("--rho-w", args.rho_w > 0, "> 0 kg/m³"),
        ("--mu", args.mu > 0, "> 0 Pa·s"),
        ("--g", args.g > 0, "> 0 m/s²"),
        # explicit Euler of dv/dt = g' - v/tau: stable for dt < 2 tau
        ("--dt-factor", 0 < args.dt_factor < 2, "in (0, 2)"),
        ("--duration", args.duration > 0, "> 0"),
        ("--samples", args.samples >= 1, ">= 1"),
    ]
    for opt, ok, rule in checks:
        if not (ok and math.isfinite(getattr(args, opt[2:].replace("-", "_")))):
            value = getattr(args, opt[2:].replace("-", "_"))
            p.error(f"{opt}={value:g} must be {rule}")
    s = run(args)
    if args.json:
        print(json.dumps(s))
    else:
        print(
            f"terminal velocity: YADE {s['terminal_velocity_yade']:.9g} m/s, analytic "
            f"{s['terminal_velocity_analytic']:.9g} m/s, relative error {s['relative_error']:.2e} "
            f"({s['steps']} steps of {s['dt']:.3g} s, {s['wall_time']:.2f} s wall)"
        )
    return 0 if s["relative_error"] <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())
