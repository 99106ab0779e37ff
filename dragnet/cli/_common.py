"""Helpers shared by the subcommands: common options, clean JSON stdout, cell/mesh records."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable, Iterator

__all__ = [
    "HelpFormatter",
    "add_command",
    "verbosity_parent",
    "stdout_to_stderr",
    "print_json",
    "cell_record",
    "mesh_record",
    "jsonable",
    "is_root",
]


def verbosity_parent(top_level: bool = False) -> argparse.ArgumentParser:
    """A parent parser with ``-v/--verbose`` (accepted before and after the command name)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument(
        "-v",
        "--verbose",
        action="count",
        # the subcommand's default must not overwrite a -v given before the command name
        default=0 if top_level else argparse.SUPPRESS,
        help="log progress to stderr (-vv: debug, with tracebacks)",
    )
    return p


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show ``(default: ...)`` only for options that have a meaningful default."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.default == []:
            return action.help
        if "default" in (action.help or ""):  # the help says it already
            return action.help
        return super()._get_help_string(action)


def add_command(
    subparsers, name: str, func: Callable[[argparse.Namespace], int], help: str, **kw
) -> argparse.ArgumentParser:
    """Add subcommand ``name`` running ``func(args)``; returns its parser for the options."""
    p = subparsers.add_parser(
        name,
        help=help,
        description=kw.pop("description", help),
        parents=[verbosity_parent()],
        formatter_class=HelpFormatter,
        **kw,
    )
    p.set_defaults(func=func)
    return p


@contextlib.contextmanager
def stdout_to_stderr(enabled: bool = True) -> Iterator[None]:
    """Send everything written to stdout (also by C libraries: gmsh, PETSc) to stderr.

    Used in ``--json`` mode so that stdout carries the JSON document only.
    """
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def jsonable(obj):
    """``obj`` with tuples as lists, numpy scalars as Python numbers and NaN/inf as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str):  # numpy scalars and arrays
        return jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj) -> None:
    """Print ``obj`` as one JSON document on stdout (strict JSON: no NaN)."""
    sys.stdout.write(json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n")
    sys.stdout.flush()


def is_root() -> bool:
    """True on MPI rank 0 (or without MPI): only rank 0 prints."""
    if "mpi4py.MPI" not in sys.modules:
        # before MPI is imported (it is heavy), the launcher's rank: Open MPI, MPICH/PMI(x)
        for var in ("OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK"):
            if os.environ.get(var, "").isdigit():
                return int(os.environ[var]) == 0
        return True
    from mpi4py import MPI

    return MPI.COMM_WORLD.rank == 0


def cell_record(cell) -> dict:
    """Geometry of a :class:`~dragnet.unitcells.UnitCell`: porosities, CGM shares, offsets."""
    small = cell.small
    rec = {
        "packing": cell.packing,
        "L": cell.L,
        "d": small.diameter if small else None,
        "pos": list(small.center) if small else None,
        "skeleton_radius": cell.design_radius,
        "contact": cell.params.contact,
        "contact_size": cell.params.contact_size,
        "porosity_design": cell.porosity(design=True),
        "porosity_analytic": cell.porosity(),
        "d_over_D": None,
        "cgm_v": None,
        "cgm_s": None,
        "offsets": None,
    }
    if small is not None:
        f = cell.features()
        rec.update(
            d_over_D=f["d_over_D"],
            cgm_v=f["cgm_v"],
            cgm_s=f["cgm_s"],
            offsets={"dx": f["dx"], "dy": f["dy"], "dz": f["dz"]},
        )
    return rec


def mesh_record(cm) -> dict:
    """Mesh of a :class:`~dragnet.unitcells.CellMesh`: porosities, physical groups, stats."""
    L3 = cm.cell.L**3
    groups = dict(cm.tags.faces)
    groups.update(cm.tags.spheres)
    groups["fluid"] = cm.tags.fluid
    return {
        "porosity_mesh": cm.stats.fluid_volume / L3,
        "porosity_geometry": cm.stats.geometric_volume / L3,
        "physical_groups": groups,
        "mesh": dataclasses.asdict(cm.stats),
    }
