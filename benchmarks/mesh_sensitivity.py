"""Sensitivity of the small-sphere drag to one mesh parameter at a time.

Solves one case at a base resolution and with single ``MeshParams`` fields multiplied by
factors, and prints unknowns, drag (normalised by ΔP L²) and its change against the base, so
that the field which controls a slowly converging case can be found (the convergence study
refines all of them at once)::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/mesh_sensitivity.py --packing FCC --d 4e-4 \\
        --pos 0.0025 0.0025 0.0025 --vary h_large=0.8,0.64,0.5 small_n=1.25 growth=0.8
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from dragnet.stokes import StokesParams, solve
from dragnet.unitcells import RESOLUTIONS, MeshParams, UnitCell


def _variants(base: MeshParams, specs: list[str]) -> list[tuple[str, MeshParams]]:
    names = {f.name for f in dataclasses.fields(MeshParams)}
    out = [("base", base)]
    for spec in specs:
        field, _, factors = spec.partition("=")
        if field not in names or not factors:
            raise SystemExit(
                f"--vary {spec!r}: expected FIELD=f1,f2,... with FIELD in {sorted(names)}"
            )
        for f in factors.split(","):
            out.append(
                (
                    f"{field}*{f}",
                    dataclasses.replace(base, **{field: getattr(base, field) * float(f)}),
                )
            )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--packing", required=True, choices=("SC", "BCC", "FCC"))
    ap.add_argument("--d", type=float, required=True, help="small-sphere diameter [m]")
    ap.add_argument("--pos", type=float, nargs=3, required=True, help="its centre [m]")
    ap.add_argument("--base", default="production", choices=tuple(RESOLUTIONS))
    ap.add_argument("--vary", nargs="+", default=[], help="FIELD=f1,f2,... (factors on the base)")
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    args = ap.parse_args(argv)
    cell = UnitCell.from_params(args.packing, d=args.d, center=tuple(args.pos), clearance=2e-5)
    ref = None
    for name, mp in _variants(RESOLUTIONS[args.base], args.vary):
        t0 = time.perf_counter()
        r = solve(cell, mp, StokesParams(solver="direct"))
        drag = r.small_drag_normalized
        ref = drag if ref is None else ref
        row = {
            "variant": name,
            "n_dofs": r.n_dofs,
            "drag": drag,
            "change": drag / ref - 1,
            "balance_error": r.balance_error,
            "wall_time_s": time.perf_counter() - t0,
        }
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            print(
                f"{name:16s} {r.n_dofs:8d} dofs  drag {drag:.6e}  {100 * row['change']:+6.2f} %  "
                f"balance {r.balance_error:.2e}  {row['wall_time_s']:5.0f} s",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
