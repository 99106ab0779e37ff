"""How the surface-integral force balance converges with the mesh (issue 3's 0.5 % target).

The variational forces balance ΔP·L² to solver precision on any mesh; the raw surface integral
of the traction does not, and its error is set by the large spheres' resolution. This script
solves skeleton cells (no small sphere) at the production-v2 settings scaled by ``--scales``
(every size × scale) and prints dofs, the surface balance error, the permeability and the
solve time, so that the mesh a 0.5 % surface balance would need can be read off.

``--split`` also prints where the surface integral changes under refinement (so where its
error is): the y-traction summed over all sphere surfaces (as a fraction of ΔP·L², before the
cut-sphere correction), split into its pressure and viscous parts, each near a contact
(within ``--near`` × R of a contact point) and elsewhere; the same sum at quadrature degree 8
(so not a quadrature error), and the part of it from μ(∇u)ᵀn, which the exact solution does not
have on a no-slip wall (a measure of the discrete traction's error).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/surface_balance.py \
        [--scales 1.0 0.7 0.5] [--out benchmarks/results/surface_balance.txt]
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/surface_balance.py --split --scales 1.0 0.7 \
        --cases "SC touching" "FCC touching" --out benchmarks/results/surface_balance_split.txt
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: (label, packing, skeleton radius [m] or None for touching spheres)
CASES = [
    ("SC open (R = 2 mm, no contacts)", "SC", 0.002),
    ("SC touching", "SC", None),
    ("BCC touching", "BCC", None),
    ("FCC touching", "FCC", None),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.7, 0.5])
    ap.add_argument("--max-dofs", type=int, default=600_000, help="skip larger problems")
    ap.add_argument("--out", type=Path, help="also write the table here")
    ap.add_argument("--cases", nargs="+", help="labels of CASES to run (default: all)")
    ap.add_argument("--split", action="store_true", help="pressure/viscous, near/far split")
    ap.add_argument("--near", type=float, default=0.3, help="near-contact radius / R")
    ap.add_argument(
        "--set",
        nargs="+",
        default=[],
        metavar="FIELD=VALUE",
        help="production-v2's MeshParams with these fields replaced (e.g. growth=0.5)",
    )
    ap.add_argument(
        "--h-large",
        nargs="+",
        default=[],
        metavar="PACKING=FACTOR",
        help="factor on h_large per packing instead of production-v2's (e.g. SC=0.5 BCC=0.5)",
    )
    args = ap.parse_args(argv)

    from dragnet.stokes import StokesParams, solve_mesh
    from dragnet.unitcells import RESOLUTIONS, UnitCell, mesh_cell

    # the study's base: the settings named "production" when it ran (production-v2 since)
    base = RESOLUTIONS["production-v2"]
    if args.h_large:
        factors = dict(base.packing_h_large)
        for item in args.h_large:
            name, _, value = item.partition("=")
            factors[name.strip().upper()] = float(value)
        base = replace(base, packing_h_large=tuple(sorted(factors.items())))
    for item in args.set:
        name, _, value = item.partition("=")
        kind = type(getattr(base, name.strip()))
        base = replace(base, **{name.strip(): kind(value)})
    lines = [
        "# OMP_NUM_THREADS=1 .venv/bin/python benchmarks/surface_balance.py "
        + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)),
        f"# {datetime.date.today()}, {platform.platform()}, load average "
        f"{os.getloadavg()[0]:.1f} (timings are not the point here)",
        f"{'case':34s} {'scale':>5s} {'dofs':>8s} {'surface bal.':>12s} {'variational':>11s} "
        f"{'permeability m2':>15s} {'total s':>7s}",
    ]
    print("\n".join(lines), flush=True)
    for label, packing, radius in CASES:
        if args.cases and label not in args.cases:
            continue
        kw = {} if radius is None else {"skeleton_radius": radius}
        cell = UnitCell.from_params(packing, **kw)
        for s in args.scales:
            mp = replace(base, scale=base.scale * s)
            cm = mesh_cell(cell, mp)
            if 6 * cm.stats.n_cells > args.max_dofs:  # P2/P1 on these meshes: ~6 dofs/cell
                print(f"{label:34s} {s:5.2f} skipped: {cm.stats.n_cells} cells", flush=True)
                break
            sp = StokesParams(solver="auto")
            res = solve_mesh(cm, sp, keep_fields=args.split)
            line = (
                f"{label:34s} {s:5.2f} {res.n_dofs:8d} {100 * res.balance_error:11.2f}% "
                f"{res.balance_error_variational:11.1e} {res.permeability:15.5e} "
                f"{res.timings.total:7.1f}"
            )
            if args.split:
                parts = _split(cm, res, sp, args.near)
                line += "\n" + " " * 4 + "  ".join(f"{k} {v:+.5f}" for k, v in parts.items())
            print(line, flush=True)
            lines.append(line)
            if args.out:  # rewritten after every row: an interrupted run keeps its rows
                tmp = args.out.with_name(args.out.name + ".tmp")
                tmp.write_text("\n".join(lines) + "\n")
                os.replace(tmp, args.out)
    return 0


def _split(cm, res, sp, near: float) -> dict:
    """Σ over the spheres of ∫ (σ n_s)_y / (ΔP L²): pressure/viscous × near-contact/elsewhere."""
    import itertools

    import numpy as np
    import ufl
    from dolfinx import fem

    from dragnet.stokes._conventions import traction_on_solid

    cell, msh = cm.cell, cm.mesh
    R = cell.large[0].radius
    centres = [c for _, c in cell._lattice(R)]
    contacts = [
        0.5 * (a + b)
        for a, b in itertools.combinations(centres, 2)
        if abs(np.linalg.norm(a - b) - 2 * R) < 1e-9 * R
        and np.all(0.5 * (a + b) > -near * R)
        and np.all(0.5 * (a + b) < cell.L + near * R)
    ]
    uh, ph = res.fields
    n = ufl.FacetNormal(msh)
    t_y = traction_on_solid(uh, ph, fem.Constant(msh, sp.mu), n)[1]
    t_p = ph * n[1]  # pressure part of (σ n_s)_y = (p n_f)_y
    x = ufl.SpatialCoordinate(msh)
    w = fem.Constant(msh, 0.0)  # indicator of the near-contact zone
    for c in contacts:
        d2 = sum((x[k] - c[k]) ** 2 for k in range(3))
        w = ufl.max_value(w, ufl.conditional(ufl.lt(d2, (near * R) ** 2), 1.0, 0.0))
    ds = ufl.Measure("ds", domain=msh, subdomain_data=cm.facet_tags)
    tot = sp.dp * cell.L**2

    def integral(e):
        forms = [fem.form(e * ds(tag)) for tag in cm.tags.spheres.values()]
        return msh.comm.allreduce(sum(fem.assemble_scalar(f) for f in forms)) / tot

    # not a quadrature error: the same sum at degree 8 (dolfinx estimates ~3 here)
    ds8 = ufl.Measure(
        "ds", domain=msh, subdomain_data=cm.facet_tags, metadata={"quadrature_degree": 8}
    )
    sum8 = msh.comm.allreduce(
        sum(fem.assemble_scalar(fem.form(t_y * ds8(tag))) for tag in cm.tags.spheres.values())
    )
    # μ (∇u)ᵀ n vanishes on a no-slip wall for the exact solution (u = 0 there and div u = 0)
    mu = fem.Constant(msh, sp.mu)
    transposed = -ufl.dot(mu * ufl.grad(uh).T, n)[1]
    return {
        "pressure near": integral(t_p * w),
        "pressure far": integral(t_p * (1 - w)),
        "viscous near": integral((t_y - t_p) * w),
        "viscous far": integral((t_y - t_p) * (1 - w)),
        "sum": integral(t_y),
        "sum (quadrature degree 8)": sum8 / tot,
        "of which mu grad(u)^T n (exactly 0)": integral(transposed),
    }


if __name__ == "__main__":
    sys.exit(main())
