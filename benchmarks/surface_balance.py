"""How the surface-integral force balance converges with the mesh (issue 3's 0.5 % target).

The variational forces balance ΔP·L² to solver precision on any mesh; the raw surface integral
of the traction does not, and its error is set by the large spheres' resolution. This script
solves skeleton cells (no small sphere) at the production settings scaled by ``--scales``
(every size × scale) and prints dofs, the surface balance error, the permeability and the
solve time, so that the mesh a 0.5 % surface balance would need can be read off.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/surface_balance.py \
        [--scales 1.0 0.7 0.5] [--out benchmarks/results/surface_balance.txt]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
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
    args = ap.parse_args(argv)

    from dragnet.stokes import StokesParams, solve_mesh
    from dragnet.unitcells import RESOLUTIONS, UnitCell, mesh_cell

    base = RESOLUTIONS["production"]
    lines = [
        f"# OMP_NUM_THREADS=1 .venv/bin/python benchmarks/surface_balance.py --scales "
        f"{' '.join(map(str, args.scales))}",
        f"# {datetime.date.today()}, {platform.platform()}, load average "
        f"{os.getloadavg()[0]:.1f} (timings are not the point here)",
        f"{'case':34s} {'scale':>5s} {'dofs':>8s} {'surface bal.':>12s} {'variational':>11s} "
        f"{'permeability m2':>15s} {'total s':>7s}",
    ]
    print("\n".join(lines), flush=True)
    for label, packing, radius in CASES:
        kw = {} if radius is None else {"skeleton_radius": radius}
        cell = UnitCell.from_params(packing, **kw)
        for s in args.scales:
            mp = replace(base, scale=base.scale * s)
            cm = mesh_cell(cell, mp)
            if 6 * cm.stats.n_cells > args.max_dofs:  # P2/P1 on these meshes: ~6 dofs/cell
                print(f"{label:34s} {s:5.2f} skipped: {cm.stats.n_cells} cells", flush=True)
                break
            res = solve_mesh(cm, StokesParams(solver="auto"))
            line = (
                f"{label:34s} {s:5.2f} {res.n_dofs:8d} {100 * res.balance_error:11.2f}% "
                f"{res.balance_error_variational:11.1e} {res.permeability:15.5e} "
                f"{res.timings.total:7.1f}"
            )
            print(line, flush=True)
            lines.append(line)
            if args.out:  # rewritten after every row: an interrupted run keeps its rows
                tmp = args.out.with_name(args.out.name + ".tmp")
                tmp.write_text("\n".join(lines) + "\n")
                os.replace(tmp, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
