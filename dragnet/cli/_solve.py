"""``dragnet solve``: Stokes flow in one unit cell and the drag on every sphere."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys

from dragnet.unitcells import RESOLUTIONS

from ._common import add_command, cell_record, is_root, print_json, stdout_to_stderr
from ._mesh import add_cell_arguments, cell_from_args

__all__ = ["register", "run", "result_record"]

log = logging.getLogger(__name__)


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``solve`` subcommand."""
    p = add_command(
        subparsers,
        "solve",
        run,
        help="solve Stokes flow in one unit cell and report the drag on every sphere",
        description=(
            "Mesh one unit cell, solve steady Stokes flow (Taylor-Hood P2/P1 on curved "
            "elements) driven by a pressure drop along +y and report the force on every sphere "
            "(variational form, with the raw surface integral as a diagnostic), flux, "
            "permeability and the force-balance error. SI units."
        ),
    )
    add_cell_arguments(p)
    g = p.add_argument_group("physics and solver")
    g.add_argument(
        "--mode",
        choices=("cell", "periodic"),
        default="cell",
        help="cell: pressure on inlet/outlet + symmetry on lateral faces; periodic: all "
        "directions periodic, driven by a body force dP/L",
    )
    g.add_argument(
        "--resolution", choices=tuple(RESOLUTIONS), default="production", help="mesh resolution"
    )
    g.add_argument(
        "--solver", choices=("auto", "iterative", "direct"), default="auto", help="linear solver"
    )
    g.add_argument("--dp", type=float, default=1.0, help="pressure drop across the cell [Pa]")
    g.add_argument("--mu", type=float, default=1e-3, help="dynamic viscosity [Pa s]")
    g.add_argument(
        "--symmetry",
        action="store_true",
        help="cell mode: solve half (a quarter) of a cell symmetric in x = L/2 (z = L/2), "
        "e.g. a small sphere centred on those planes, and rebuild the whole cell's forces",
    )
    g.add_argument("--json", action="store_true", help="print one JSON object on stdout only")
    return p


def result_record(res, cell, resolution=None) -> dict:
    """The JSON record of a :class:`~dragnet.stokes.StokesResult` (keys of the CLI contract)."""
    rec = cell_record(cell)
    rec.update(
        mode=res.params.mode,
        resolution=resolution,
        mirror=res.mirror_label,  # as the dataset CSVs write it: none, x, z or xz
        forces=[
            {
                "name": f.name,
                "F": list(f.F),
                "F_surface": list(f.F_surface),
                "cut_correction": f.cut_correction,
                "fraction": f.fraction,
            }
            for f in res.forces
        ],
        face_forces=res.face_forces,
        small_drag=res.small_drag if cell.small else None,
        small_drag_normalized=res.small_drag_normalized if cell.small else None,
        small_drag_surface_normalized=res.small_drag_surface_normalized if cell.small else None,
        superficial_velocity=res.superficial_velocity,
        porosity=res.porosity,
        balance_error_faces=res.balance_error_faces,
        **res.diagnostics(),
        wall_time_s=res.timings.total,
        timings=dataclasses.asdict(res.timings),
        mesh=dataclasses.asdict(res.mesh),
        mesh_params=res.mesh_params,
        versions=res.versions,
        n_ranks=res.n_ranks,
    )
    return rec


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet solve``."""
    from dragnet.stokes import StokesParams

    if not (math.isfinite(args.dp) and args.dp != 0):
        raise ValueError(
            f"--dp={args.dp} must be a finite, nonzero pressure drop [Pa] "
            "(the normalised drags divide by dP L^2)"
        )
    cell = cell_from_args(args)
    params = StokesParams(
        mode=args.mode, solver=args.solver, dp=args.dp, mu=args.mu, symmetry=args.symmetry
    )

    def progress(msg):  # stage lines on stderr (free in --json mode too), rank 0 only
        if is_root():
            print(f"dragnet solve: {msg}", file=sys.stderr, flush=True)

    with stdout_to_stderr(args.json):
        from dragnet.stokes import solve

        progress(f"meshing the {cell.packing} cell at {args.resolution} resolution ...")
        res = solve(cell, args.resolution, params, progress=progress)
        rec = result_record(res, cell, args.resolution)
    if not is_root():
        return 0
    if args.json:
        print_json(rec)
        return 0
    print(
        f"{cell.packing} cell, {args.mode} mode, {args.resolution} mesh: "
        f"{res.mesh.n_cells} cells, {res.n_dofs} dofs, {res.solver.ksp}, "
        f"{res.solver.iterations} it, {res.timings.total:.1f} s"
    )
    for f in res.forces:
        print(
            f"  {f.name:12s} F = ({f.F[0]: .4e}, {f.F[1]: .4e}, {f.F[2]: .4e}) N"
            f"   F_y/(dP L^2) = {res.normalized(f.F[1]):.5g}"
        )
    if cell.small:
        print(
            f"  small sphere: F_y/(dP L^2) = {res.small_drag_normalized:.6g} "
            f"(CGM-V {rec['cgm_v']:.4g}, CGM-S {rec['cgm_s']:.4g})"
        )
    print(
        f"  flux {res.flux:.5e} m^3/s, permeability {res.permeability:.5e} m^2, "
        f"porosity {res.porosity:.5f}"
    )
    print(
        f"  force balance error: surface integral {res.balance_error:.2e}, "
        f"variational {res.balance_error_variational:.2e}"
    )
    return 0
