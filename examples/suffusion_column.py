"""A small suffusion column in the spirit of Chapter 4: YADE fines in a fixed skeleton, Darcy–DEM.

Set-up (``--demo``; the default is closer to the study's 1 cm x 1 cm x 5 cm specimen):

- a fixed simple-cubic skeleton of touching coarse spheres (D = 3 mm, ``nx x ny x nz`` of
  them) between four lateral walls; glass, ρ_s = 2500 kg/m³;
- fines (d = 0.3 mm, d/D = 0.1, as in Chapter 4) placed at random in the pore space (no
  overlaps); E = 0.1 MPa, ν = 0.3, friction angle 17.2°, NewtonIntegrator damping 0.3 (the
  study's contact parameters);
- the column [0, H] is cut into M cells. Every k DEM steps the
  :class:`dragnet.dem_hook.yade.DragCoupling` PyRunner reads every sphere in bulk, erases the
  fines whose centre fell below the outlet (z < −d: counted as eroded), bins porosity and
  specific surface per cell (exact slab cuts), computes K by Kozeny–Carman (eq. 4.8), solves
  the 1-D Darcy problem with dolfinx (eq. 4.7, heads at the bottom and top), and applies to
  each fine the drag of the selected law (CGM-V eq. 4.4, CGM-S eq. 5.12, or the network via
  ``predict_drag``) from its cell's driving gradient γ_w dh/dz, plus buoyancy, with setPermF.

Hydraulic gradient: the seepage is downward (head higher at the top), so the drag adds to the
submerged weight. At a mean gradient i = Δh/H the CGM-V drag on a fine is γ_w i V / (1 − n),
about 1.1 × its submerged weight (ρ_s − ρ_w) g V at i = 1 and n ≈ 0.42 (the study applied 5 cm
over 5 cm, i = 1). The default i = 1 keeps that ratio: fines that are not trapped on top of the
coarse spheres leave within ~0.1 s of simulated time, which keeps the demo short. Like the
study's coarse-grid drag the force does not depend on the fines' velocity; only the contacts
and the local damping slow them.

Outputs in ``--out``: ``suffusion.csv`` (time, eroded and remaining count and mass, porosity
and head gradient per cell) and ``suffusion.png``. ``--json`` prints a summary (one line).
Mass bookkeeping: eroded + remaining == initial, in counts and in mass (exact).

    .venv/bin/python examples/suffusion_column.py --demo --law cgm_s --out /tmp/suff --json
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from dragnet._io import atomic_write_text, save_figure


@dataclass(frozen=True)
class Config:
    """Column, particles, flow and run parameters (SI units)."""

    nx: int = 3
    ny: int = 3
    nz: int = 16
    D: float = 3e-3
    d: float = 0.3e-3
    fines_fraction: float = 0.057  #: fines volume / column volume (Chapter 4: 20000 fines)
    rho_s: float = 2500.0
    young: float = 1e5
    poisson: float = 0.3
    friction_deg: float = 17.2
    damping: float = 0.3
    n_cells: int = 4
    gradient: float = 1.0  #: mean hydraulic gradient Δh / H (downward seepage)
    every: int = 10
    duration: float = 0.3  #: simulated time [s]
    dt_safety: float = 0.5  #: dt = dt_safety × PWaveTimeStep
    log_every: int = 5  #: coupling updates between CSV rows
    seed: int = 1
    g: float = 9.81
    rho_w: float = 1000.0
    mu: float = 1e-3

    def __post_init__(self):
        checks = [
            ("nx", self.nx >= 1, ">= 1"),
            ("ny", self.ny >= 1, ">= 1"),
            ("nz", self.nz >= 2, ">= 2"),
            ("D", self.D > 0, "> 0 m"),
            ("d", 0 < self.d < self.D, "in (0, D)"),
            ("fines_fraction", 0 < self.fines_fraction < 1 - math.pi / 6, "in (0, 0.476)"),
            ("rho_w", self.rho_w > 0, "> 0 kg/m³"),
            ("rho_s", self.rho_s > self.rho_w, "> rho_w"),
            ("n_cells", self.n_cells >= 1, ">= 1"),
            # the outlet is at the bottom: the seepage must be downward (or none)
            ("gradient", self.gradient >= 0, ">= 0 (downward seepage)"),
            ("every", self.every >= 1, ">= 1"),
            ("duration", self.duration > 0, "> 0 s"),
            ("dt_safety", 0 < self.dt_safety <= 1, "in (0, 1]"),
            ("log_every", self.log_every >= 1, ">= 1"),
            ("g", self.g > 0, "> 0 m/s²"),
            ("mu", self.mu > 0, "> 0 Pa·s"),
        ]
        for name, ok, rule in checks:
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)} must be {rule}")


DEMO = {"nx": 2, "ny": 2, "nz": 8, "duration": 0.15}


def place_fines(cfg: Config, coarse: np.ndarray, rng) -> np.ndarray:
    """Non-overlapping fines in the pore space: a random subset of a jittered lattice."""
    L, Ly, H = cfg.nx * cfg.D, cfg.ny * cfg.D, cfg.nz * cfg.D
    r, R = cfg.d / 2, cfg.D / 2
    s = 1.1 * cfg.d  # lattice spacing; jitter keeps neighbours apart
    # a margin of 0.05 d from both walls of each axis, wider than the jitter below
    gx = np.arange(r + 0.05 * cfg.d, L - r - 0.05 * cfg.d, s)
    gy = np.arange(r + 0.05 * cfg.d, Ly - r - 0.05 * cfg.d, s)
    gz = np.arange(r + 0.05 * cfg.d, H - r - 0.05 * cfg.d, s)
    pts = np.stack(np.meshgrid(gx, gy, gz, indexing="ij"), -1).reshape(-1, 3)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(coarse).query(pts)
    free = pts[dist > R + r + 0.05 * cfg.d]
    n = int(round(cfg.fines_fraction * L * Ly * H / (math.pi / 6 * cfg.d**3)))
    if n > len(free):
        raise ValueError(f"{n} fines do not fit: {len(free)} free sites; lower fines_fraction")
    pick = free[rng.choice(len(free), n, replace=False)]
    jitter = rng.uniform(-0.045 * cfg.d, 0.045 * cfg.d, pick.shape)
    return pick + jitter


def run(cfg: Config, law: str, out: Path) -> dict:
    """Build the column in YADE, run the Darcy–DEM loop, write CSV and PNG, return a summary."""
    from dragnet.coupling import MirrorImages, SeepageColumn
    from dragnet.dem_hook.yade import DragCoupling, import_yade

    yade = import_yade()
    O, utils, w = yade.O, yade.utils, yade.wrapper  # noqa: E741 - YADE's name
    rng = np.random.default_rng(cfg.seed)

    L, Ly, H = cfg.nx * cfg.D, cfg.ny * cfg.D, cfg.nz * cfg.D
    i, j, k = np.meshgrid(np.arange(cfg.nx), np.arange(cfg.ny), np.arange(cfg.nz), indexing="ij")
    coarse = (np.column_stack([i.ravel(), j.ravel(), k.ravel()]) + 0.5) * cfg.D
    fines = place_fines(cfg, coarse, rng)

    mat = O.materials.append(
        w.FrictMat(
            young=cfg.young,
            poisson=cfg.poisson,
            density=cfg.rho_s,
            frictionAngle=math.radians(cfg.friction_deg),
        )
    )
    walls = [
        utils.wall(0.0, axis=0, material=mat),
        utils.wall(L, axis=0, material=mat),
        utils.wall(0.0, axis=1, material=mat),
        utils.wall(Ly, axis=1, material=mat),
    ]
    O.bodies.append(walls)
    O.bodies.append([utils.sphere(tuple(c), cfg.D / 2, fixed=True, material=mat) for c in coarse])
    fine_ids = O.bodies.append([utils.sphere(tuple(c), cfg.d / 2, material=mat) for c in fines])
    m_fine = O.bodies[fine_ids[0]].state.mass
    mass0 = math.fsum(O.bodies[b].state.mass for b in fine_ids)

    O.engines = [
        w.ForceResetter(),
        w.InsertionSortCollider([w.Bo1_Sphere_Aabb(), w.Bo1_Wall_Aabb()]),
        w.InteractionLoop(
            [w.Ig2_Sphere_Sphere_ScGeom(), w.Ig2_Wall_Sphere_ScGeom()],
            [w.Ip2_FrictMat_FrictMat_FrictPhys()],
            [w.Law2_ScGeom_FrictPhys_CundallStrack()],
        ),
        w.NewtonIntegrator(gravity=(0.0, 0.0, -cfg.g), damping=cfg.damping),
    ]
    O.dt = cfg.dt_safety * utils.PWaveTimeStep()

    z_edges = np.linspace(0.0, H, cfg.n_cells + 1)
    dh = cfg.gradient * H
    column = SeepageColumn(
        z_edges,
        L * Ly,
        head_bottom=0.0,
        head_top=dh,
        rho_s=cfg.rho_s,
        rho_w=cfg.rho_w,
        mu=cfg.mu,
        g=cfg.g,
    )

    fine_set = set(fine_ids)
    fine_arr = np.asarray(fine_ids)
    eroded: list[tuple[float, int, float]] = []  # (time, id, mass)
    z_out = -cfg.d

    def outlet(coupling, pos):
        ids = coupling.sphere_ids
        gone = ids[(pos[:, 2] < z_out) & np.isin(ids, fine_arr)]
        t = O.time
        for b in gone.tolist():
            eroded.append((t, b, O.bodies[b].state.mass))
        return gone

    # network: predict_drag's boxes (side 2 D, SC) see the skeleton continued across the
    # walls by mirror images (walls = symmetry planes, as the unit cells' lateral faces)
    images = MirrorImages((0.0, 0.0), (L, Ly), axes=(0, 1), margin=1.5 * cfg.D)
    coupling = DragCoupling(
        law,
        every=cfg.every,
        flow=column,
        rho_w=cfg.rho_w,
        mu=cfg.mu,
        on_state=outlet,
        images=images if law == "network" else None,
    )
    coupling.install()

    rows = []
    m = cfg.n_cells

    def log():
        n_rem = len(coupling.dynamic_ids)  # fines still in the scene (independent count)
        sol, bins = column.solution, column.bins
        rows.append(
            [O.time, len(eroded), math.fsum(e[2] for e in eroded), n_rem, n_rem * m_fine]
            + bins.porosity.tolist()
            + sol.head_gradient.tolist()
        )

    n_steps = math.ceil(cfg.duration / O.dt)
    block = cfg.every * cfg.log_every
    t0 = time.perf_counter()
    O.step()  # iteration 0: the coupling runs first (initRun), then the DEM step
    log()
    porosity0 = column.bins.porosity.copy()
    grad0 = column.solution.head_gradient.copy()
    k0 = column.conductivity.copy()
    done = 1
    while done < n_steps:
        nb = min(block, n_steps - done)
        for _ in range(nb):
            O.step()
        done += nb
        log()  # state of the last coupling update (at most k steps old)
    wall = time.perf_counter() - t0

    # bookkeeping: every fine is either eroded (erased, recorded) or still a body
    remaining = [b for b in O.bodies if b.id in fine_set]
    n_rem, n_er = len(remaining), len(eroded)
    mass_rem = math.fsum(b.state.mass for b in remaining)
    mass_er = math.fsum(e[2] for e in eroded)
    p_rem = np.array([tuple(b.state.pos) for b in remaining]).reshape(-1, 3)
    z_rem = p_rem[:, 2]
    # a remaining fine must still be in the column: between the walls, neither far below the
    # outlet (erased at most `every` steps after passing it) nor thrown out at the top
    r = cfg.d / 2
    in_domain = (
        (p_rem[:, 0] >= -r)
        & (p_rem[:, 0] <= L + r)
        & (p_rem[:, 1] >= -r)
        & (p_rem[:, 1] <= Ly + r)
        & (z_rem >= z_out - cfg.D)
        & (z_rem <= H + cfg.D)
    )

    out.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = out / "suffusion.csv", out / "suffusion.png"
    header = (
        ["time_s", "eroded_count", "eroded_mass_kg", "remaining_count", "remaining_mass_kg"]
        + [f"porosity_cell{c}" for c in range(m)]
        + [f"head_gradient_cell{c}" for c in range(m)]
    )
    buf = io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(header)
    wr.writerows(rows)
    atomic_write_text(csv_path, buf.getvalue())  # never a half-written CSV under its name
    _plot(png_path, np.array(rows, dtype=float), m, mass0, law, z_edges)

    st = coupling.stats
    return {
        "law": law,
        "config": asdict(cfg),
        "n_coarse": len(coarse),
        "n_fines_initial": len(fine_ids),
        "eroded_count": n_er,
        "remaining_count": n_rem,
        "remaining_in_column": int(np.sum(z_rem >= 0)),
        "remaining_in_domain": int(np.sum(in_domain)),
        "initial_mass_kg": mass0,
        "eroded_mass_kg": mass_er,
        "remaining_mass_kg": mass_rem,
        "eroded_fraction": n_er / len(fine_ids),
        "count_balance": len(fine_ids) - n_er - n_rem,
        # one exactly rounded sum over the same fines: exact when nothing is lost or doubled
        "mass_balance_rel": abs(
            mass0 - math.fsum([e[2] for e in eroded] + [b.state.mass for b in remaining])
        )
        / mass0,
        "porosity_initial": porosity0.tolist(),
        "porosity_final": column.bins.porosity.tolist(),
        "skeleton_porosity": 1 - math.pi / 6,
        "conductivity_initial": k0.tolist(),
        "conductivity_final": column.conductivity.tolist(),
        "head_gradient_initial": grad0.tolist(),
        "head_gradient_final": column.solution.head_gradient.tolist(),
        "z_edges": z_edges.tolist(),
        "dt": O.dt,
        "dem_steps": int(O.iter),
        "simulated_time": O.time,
        "wall_time": wall,
        "coupling_calls": st["calls"],
        "coupling_time": st["total"],
        "coupling_share": st["total"] / wall,
        "csv": str(csv_path),
        "png": str(png_path),
        "rows": len(rows),
    }


def _plot(path, rows, m, mass0, law, z_edges):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rows[:, 0]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    a1.plot(t, rows[:, 2] * 1e6, "k-")
    a1.axhline(mass0 * 1e6, color="0.6", ls="--", lw=0.8, label="initial fines mass")
    a1.set_xlabel("t [s]")
    a1.set_ylabel("cumulative eroded mass [mg]")
    a1.legend(loc="lower right")
    a1.set_title(f"eroded mass ({law})")
    for c in range(m):
        lab = f"cell {c} ({z_edges[c] * 1e3:.0f}–{z_edges[c + 1] * 1e3:.0f} mm)"
        a2.plot(t, rows[:, 5 + c], label=lab)
    a2.axhline(1 - math.pi / 6, color="0.6", ls="--", lw=0.8)
    a2.set_xlabel("t [s]")
    a2.set_ylabel("porosity")
    a2.set_title("porosity per cell (dashed: skeleton)")
    a2.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--law", choices=("cgm_v", "cgm_s", "network"), default="cgm_s")
    p.add_argument("--demo", action="store_true", help=f"small column: {DEMO}")
    p.add_argument("--out", default="suffusion_out", help="output folder (suffusion_out)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--duration", type=float, help="simulated time [s]")
    p.add_argument("--gradient", type=float, help="mean hydraulic gradient Δh/H (1.0)")
    p.add_argument("--every", type=int, help="DEM steps between coupling updates (10)")
    p.add_argument("--cells", type=int, help="column cells (4)")
    p.add_argument("--seed", type=int, help="random seed of the fines (1)")
    args = p.parse_args(argv)
    kw = dict(DEMO) if args.demo else {}
    for name, key in [
        ("duration", "duration"),
        ("gradient", "gradient"),
        ("every", "every"),
        ("cells", "n_cells"),
        ("seed", "seed"),
    ]:
        if getattr(args, name) is not None:
            kw[key] = getattr(args, name)
    try:
        cfg = Config(**kw)
    except ValueError as err:
        p.error(str(err))
    try:
        s = run(cfg, args.law, Path(args.out))
    except ImportError as err:
        print(f"suffusion_column: {err}", file=sys.stderr)
        return 3
    if args.json:
        print(json.dumps(s))
    else:
        print(
            f"{s['law']}: {s['n_fines_initial']} fines, eroded {s['eroded_count']} "
            f"({100 * s['eroded_fraction']:.1f} %), remaining {s['remaining_count']}; porosity "
            f"{np.round(s['porosity_initial'], 3).tolist()} -> "
            f"{np.round(s['porosity_final'], 3).tolist()}; {s['dem_steps']} steps, "
            f"{s['wall_time']:.1f} s wall; {s['csv']}, {s['png']}"
        )
    ok = s["count_balance"] == 0 and s["mass_balance_rel"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
