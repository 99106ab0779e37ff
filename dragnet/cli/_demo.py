"""``dragnet demo``: the main job on a small embedded default.

One cell with a small sphere per packing, run through a list of :data:`STEPS`. Today the steps
are geometry and mesh; solve, train and predict will be appended here as they land, each a
function ``step(case, record, args) -> dict`` whose result is merged into the case's record.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from dragnet.unitcells import RESOLUTIONS

from ._common import add_command, cell_record, is_root, mesh_record, print_json, stdout_to_stderr

__all__ = ["DemoCase", "DEMO_CASES", "Step", "STEPS", "register", "run"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoCase:
    """One embedded demo cell (SI units)."""

    packing: str
    d: float
    pos: tuple[float, float, float]

    def cell(self):
        """The :class:`~dragnet.unitcells.UnitCell` of this case."""
        from dragnet.unitcells import UnitCell

        return UnitCell.from_params(self.packing, d=self.d, center=self.pos)


#: The embedded default: one small sphere per packing (L = 0.01 m).
DEMO_CASES = (
    DemoCase("SC", 1e-3, (5e-3, 5e-3, 5e-3)),
    DemoCase("BCC", 1e-3, (5e-3, 1e-3, 1e-3)),
    DemoCase("FCC", 5e-4, (5e-3, 5e-3, 5e-3)),
)


@dataclass(frozen=True)
class Step:
    """A step of the demo: ``run(case, record, args)`` returns fields to add to ``record``."""

    name: str
    run: Callable[[DemoCase, dict, argparse.Namespace], dict]


def _geometry(case: DemoCase, rec: dict, args) -> dict:
    cell = case.cell()
    rec["_cell"] = cell  # handed to later steps, not reported
    return cell_record(cell)


def _mesh(case: DemoCase, rec: dict, args) -> dict:
    from dragnet.unitcells import mesh_cell

    cm = mesh_cell(rec["_cell"], args.resolution)
    rec["_mesh"] = cm
    out = mesh_record(cm)
    out["resolution"] = args.resolution
    return out


#: The demo pipeline, in order. Append solve/train/predict steps here.
STEPS: tuple[Step, ...] = (
    Step("geometry", _geometry),
    Step("mesh", _mesh),
)


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``demo`` subcommand."""
    p = add_command(
        subparsers,
        "demo",
        run,
        help="run the main job on its small embedded default (one cell per packing)",
        description=(
            "Run the pipeline (" + " -> ".join(s.name for s in STEPS) + ") on one cell with a "
            "small sphere per packing: "
            + "; ".join(f"{c.packing} d={c.d:g} m at {c.pos} m" for c in DEMO_CASES)
            + ". Prints porosities (design, meshed geometry, mesh), mesh size, physical groups "
            "and the CGM-V / CGM-S drag shares of the small sphere."
        ),
    )
    p.add_argument(
        "--resolution",
        choices=tuple(RESOLUTIONS),
        default="coarse",
        help="named mesh resolution",
    )
    p.add_argument(
        "--packing",
        action="append",
        metavar="P",
        help="run only this packing (repeatable; default: all of "
        + ", ".join(c.packing for c in DEMO_CASES)
        + ")",
    )
    p.add_argument("--json", action="store_true", help="print one JSON list on stdout only")
    return p


def _select(packings: list[str] | None) -> list[DemoCase]:
    if not packings:
        return list(DEMO_CASES)
    known = {c.packing: c for c in DEMO_CASES}
    out = []
    for p in packings:
        key = "FCC" if p.upper() == "CCP" else p.upper()
        if key not in known:
            raise ValueError(f"--packing={p!r} is not one of {tuple(known)}")
        out.append(known[key])
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet demo``."""
    cases = _select(args.packing)
    records = []
    with stdout_to_stderr(args.json):
        for case in cases:
            rec: dict = {"case": f"{case.packing} d={case.d:g} m at {case.pos} m", "timings_s": {}}
            for step in STEPS:
                t0 = time.perf_counter()
                log.info("%s: %s", case.packing, step.name)
                rec.update(step.run(case, rec, args))
                rec["timings_s"][step.name] = time.perf_counter() - t0
            records.append({k: v for k, v in rec.items() if not k.startswith("_")})
            if not args.json and is_root():
                print(format_record(records[-1]), flush=True)
    if args.json and is_root():
        print_json(records)
    return 0


def format_record(rec: dict) -> str:
    """Human-readable lines for one demo case."""
    m = rec["mesh"]
    groups = ", ".join(f"{k}={v}" for k, v in rec["physical_groups"].items())
    t = " + ".join(f"{k} {v:.1f} s" for k, v in rec["timings_s"].items())
    return "\n".join(
        [
            f"{rec['packing']}: small sphere d = {rec['d']:g} m at {tuple(rec['pos'])} m, "
            f"d/D = {rec['d_over_D']:.4g}",
            f"  porosity: design {rec['porosity_design']:.6f}, meshed geometry "
            f"{rec['porosity_analytic']:.6f}, mesh {rec['porosity_mesh']:.6f}",
            f"  mesh ({rec['resolution']}): {m['n_cells']} cells (order-{m['order']} tetrahedra), "
            f"{m['n_nodes']} nodes",
            f"  physical groups: {groups}",
            f"  small sphere drag share: CGM-V {rec['cgm_v']:.4g}, CGM-S {rec['cgm_s']:.4g}",
            f"  time: {t}",
        ]
    )
