"""``dragnet mesh``: build and mesh one unit cell, report porosities, groups and mesh stats."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from dragnet.unitcells import CONTACT_TREATMENTS, PACKINGS, RESOLUTIONS

from ._common import add_command, cell_record, is_root, mesh_record, print_json, stdout_to_stderr

__all__ = ["register", "run", "cell_from_args", "add_cell_arguments"]

log = logging.getLogger(__name__)


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``mesh`` subcommand."""
    p = add_command(
        subparsers,
        "mesh",
        run,
        help="mesh one unit cell (gmsh -> dolfinx) and report porosities and mesh statistics",
        description=(
            "Build a unit cell of touching large spheres with one small sphere, mesh its fluid "
            "domain with gmsh (curved order-2 tetrahedra by default) and report porosities, "
            "physical groups and mesh statistics. Lengths in metres; flow along +y, inlet y=0."
        ),
    )
    add_cell_arguments(p)
    g = p.add_argument_group("mesh and output")
    g.add_argument(
        "--resolution",
        choices=tuple(RESOLUTIONS),
        default="production",
        help="named mesh resolution (dragnet.unitcells.RESOLUTIONS)",
    )
    g.add_argument("--out", type=Path, metavar="FILE.xdmf", help="write mesh and tags to XDMF")
    g.add_argument("--msh", type=Path, metavar="FILE.msh", help="write the gmsh mesh")
    g.add_argument("--json", action="store_true", help="print one JSON object on stdout only")
    return p


def add_cell_arguments(p: argparse.ArgumentParser) -> None:
    """The options describing one unit cell (shared by ``mesh`` and ``solve``)."""
    g = p.add_argument_group("cell")
    g.add_argument(
        "--packing",
        required=True,
        metavar="{" + ",".join(PACKINGS) + "}",
        help="skeleton packing (case-insensitive; CCP is accepted for FCC)",
    )
    g.add_argument("--L", type=float, default=0.01, metavar="L", help="cell side [m]")
    g.add_argument("--d", type=float, metavar="D", help="small-sphere diameter [m]")
    g.add_argument(
        "--pos", type=float, nargs=3, metavar=("X", "Y", "Z"), help="small-sphere centre [m]"
    )
    g.add_argument(
        "--no-small", action="store_true", help="skeleton only (no small sphere; --d/--pos unused)"
    )
    g.add_argument(
        "--skeleton-radius",
        type=float,
        metavar="R",
        help="large-sphere radius [m] (default: touching spheres); smaller -> no contacts",
    )
    g.add_argument(
        "--contact",
        choices=CONTACT_TREATMENTS,
        default="neck",
        help="treatment of the point contacts of a touching skeleton",
    )
    g.add_argument(
        "--contact-size",
        type=float,
        default=0.15,
        metavar="S",
        help="neck radius / R ('neck') or relative radius reduction ('shrink')",
    )
    g.add_argument(
        "--clearance",
        type=float,
        default=0.0,
        metavar="C",
        help="smallest allowed gap [m] between the small sphere and a large sphere or neck",
    )
    g.add_argument(
        "--face-clearance",
        type=float,
        default=None,
        metavar="C",
        help="smallest allowed gap [m] between the small sphere and a cell face (a mirror "
        "plane; default: half the clearance, as in 'dragnet generate')",
    )


def cell_from_args(args: argparse.Namespace):
    """The :class:`~dragnet.unitcells.UnitCell` described by the ``mesh`` options.

    Raises :class:`ValueError` (incl. ``PlacementError``) naming the bad value.
    """
    from dragnet.unitcells import CellParams, PlacementError, SmallSphere, UnitCell

    small = None
    if not args.no_small:
        if args.d is None or args.pos is None:
            raise ValueError("--d and --pos are required (or give --no-small for a skeleton only)")
        try:
            small = SmallSphere(args.d, tuple(args.pos))
        except ValueError as err:
            raise ValueError(f"small sphere (--d, --pos): {err}") from None
    params = CellParams(
        args.packing,
        L=args.L,
        small=small,
        skeleton_radius=args.skeleton_radius,
        contact=args.contact,
        contact_size=args.contact_size,
        clearance=args.clearance,
        face_clearance=args.face_clearance,
    )
    try:
        return UnitCell(params)
    except PlacementError as err:
        if small is None:
            raise
        d_max = _largest_d(params)
        hint = (
            f"at this position --d must be below {d_max:.4g} m"
            if d_max > 0
            else "no small sphere fits at this position"
        )
        raise PlacementError(f"{err}; {hint}") from None


def _largest_d(params) -> float:
    """The largest small-sphere diameter [m] accepted at ``params.small``'s centre (0: none)."""
    from dataclasses import replace

    from dragnet.unitcells import SmallSphere, UnitCell

    def fits(d):
        try:
            UnitCell(replace(params, small=SmallSphere(d, params.small.center)))
        except ValueError:  # PlacementError included
            return False
        return True

    lo, hi = 0.0, params.small.diameter
    if not fits(lo + 1e-12 * params.L):
        return 0.0
    for _ in range(50):  # bisection to ~1e-15 L: placements are pure geometry, microseconds
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def _check_output(option: str, path: Path | None) -> None:
    if path is None:
        return
    parent = path.expanduser().resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{option}={str(path)!r}: directory {str(parent)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"{option}={str(path)!r} is a directory; give the file's path")


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet mesh``."""
    cell = cell_from_args(args)  # validate everything before the heavy imports
    _check_output("--out", args.out)
    _check_output("--msh", args.msh)
    with stdout_to_stderr(args.json):
        from dragnet.unitcells import mesh_cell

        t0 = time.perf_counter()
        cm = mesh_cell(cell, args.resolution, msh_path=args.msh)
        files = {}
        if args.msh is not None:
            files["msh"] = str(args.msh)
        if args.out is not None:
            files["xdmf"] = str(cm.write_xdmf(args.out))
        rec = cell_record(cell)
        rec["resolution"] = args.resolution
        rec.update(mesh_record(cm))
        rec["files"] = files
        rec["wall_time_s"] = time.perf_counter() - t0
    if not is_root():
        return 0
    if args.json:
        print_json(rec)
    else:
        print(format_summary(rec))
    return 0


def _fmt_pos(pos) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in pos) + ")"


def format_summary(rec: dict) -> str:
    """A short human-readable summary of a ``mesh`` record."""
    lines = []
    head = f"{rec['packing']} cell, L = {rec['L']:.6g} m"
    if rec["d"] is not None:
        head += (
            f", small sphere d = {rec['d']:.6g} m at {_fmt_pos(rec['pos'])} m, "
            f"d/D = {rec['d_over_D']:.4g}"
        )
    else:
        head += ", no small sphere"
    lines.append(head)
    pm = rec["porosity_mesh"]
    lines.append(
        f"  porosity: design {rec['porosity_design']:.6f}, meshed geometry "
        f"{rec['porosity_analytic']:.6f}, mesh {pm:.6f}"
        if pm is not None
        else "  porosity: ?"
    )
    m = rec["mesh"]
    lines.append(
        f"  mesh ({rec['resolution']}): {m['n_cells']} order-{m['order']} tetrahedra, "
        f"{m['n_nodes']} nodes, edges {m['h_min']:.3g}..{m['h_max']:.3g} m, quality min "
        f"{m['quality_min']:.3f} mean {m['quality_mean']:.3f}, {m['wall_time_s']:.1f} s"
    )
    groups = " ".join(f"{k}={v}" for k, v in rec["physical_groups"].items())
    lines.append(f"  physical groups: {groups}")
    if rec["cgm_v"] is not None:
        off = rec["offsets"]
        lines.append(
            f"  small sphere: CGM-V share {rec['cgm_v']:.4g}, CGM-S share {rec['cgm_s']:.4g}, "
            f"offset to nearest large centre ({off['dx']:.4g}, {off['dy']:.4g}, "
            f"{off['dz']:.4g}) m"
        )
    for kind, path in rec.get("files", {}).items():
        lines.append(f"  wrote {kind}: {path}")
    return "\n".join(lines)
