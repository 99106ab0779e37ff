"""From a unit cell to a distributed dolfinx mesh with tags, and to files for ParaView."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ._cell import UnitCell
from ._gmsh import (
    RESOLUTIONS,
    CellTags,
    MeshParams,
    MeshStats,
    build,
    check_meshable,
    check_mirror,
    generate_mesh,
    gmsh_session,
)

__all__ = ["CellMesh", "mesh_cell", "write_msh"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CellMesh:
    """A meshed cell on a communicator.

    Attributes
    ----------
    cell : UnitCell
        The geometry.
    mesh : dolfinx.mesh.Mesh
        Distributed mesh (curved when ``params.order == 2``).
    cell_tags, facet_tags : dolfinx.mesh.MeshTags
        Volume and facet physical groups (tags as in ``tags``).
    tags : CellTags
        Physical-group tags and names.
    stats : MeshStats
        Statistics from gmsh (computed on rank 0, broadcast).
    params : MeshParams
        The mesh settings used.
    periodic : bool
        Whether opposite faces carry identical meshes.
    mirror : tuple of bool
        Whether only the part x <= L/2 (z <= L/2) of a symmetric cell is meshed
        (:func:`dragnet.unitcells.build`); ``stats`` then describe that part.
    """

    cell: UnitCell
    mesh: object
    cell_tags: object
    facet_tags: object
    tags: CellTags
    stats: MeshStats
    params: MeshParams
    periodic: bool = False
    mirror: tuple = (False, False)

    def write_xdmf(self, path: str | os.PathLike) -> Path:
        """Write mesh and tags to XDMF (+ .h5) for ParaView; returns the path."""
        from dolfinx.io import XDMFFile

        from dragnet._compat import write_meshtags

        path = Path(path)
        comm = self.mesh.comm
        self.cell_tags.name = "cell_tags"
        self.facet_tags.name = "facet_tags"
        # written into a fresh folder next to the target, then moved into place (.h5 first,
        # then the .xdmf that names it): an interrupted run leaves no torn pair under the
        # final names
        # every rank takes part in each collective below, also when one of them fails
        made = None
        if comm.rank == 0:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                made = ("", tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}."))
            except OSError as err:
                made = (f"{type(err).__name__}: {err}", "")
        err, tmpdir = comm.bcast(made, root=0)
        if err:
            raise OSError(f"cannot write {path}: {err}")
        tmp = Path(tmpdir) / path.name
        failure = ""
        try:
            with XDMFFile(comm, str(tmp), "w") as f:
                f.write_mesh(self.mesh)
                self.mesh.topology.create_connectivity(2, 3)
                write_meshtags(f, self.cell_tags, self.mesh)
                write_meshtags(f, self.facet_tags, self.mesh)
        except Exception as e:  # noqa: BLE001 - agreed on by all ranks below
            failure = f"{type(e).__name__}: {e}"
        failure = next((f for f in comm.allgather(failure) if f), "")
        if comm.rank == 0:
            if not failure:
                try:
                    # the old .xdmf goes first: a crash between the moves leaves no .xdmf
                    # (nothing that looks complete), never a new .h5 beside an old .xdmf
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(path)
                    os.replace(tmp.with_suffix(".h5"), path.with_suffix(".h5"))
                    os.replace(tmp, path)
                except OSError as e:
                    failure = f"{type(e).__name__}: {e}"
            shutil.rmtree(tmpdir, ignore_errors=True)
        failure = comm.bcast(failure, root=0)
        if failure:
            raise OSError(f"cannot write {path}: {failure}")
        return path


def mesh_cell(
    cell: UnitCell,
    params: MeshParams | str = "production",
    comm=None,
    msh_path: str | os.PathLike | None = None,
    periodic: bool = False,
    mirror=(False, False),
) -> CellMesh:
    """Build and mesh ``cell`` with gmsh on rank 0 and distribute it with dolfinx.

    Parameters
    ----------
    cell : UnitCell
        The geometry.
    params : MeshParams or str
        Mesh settings or a name in :data:`RESOLUTIONS`.
    comm : mpi4py communicator, optional
        Defaults to ``MPI.COMM_WORLD``.
    msh_path : path, optional
        Also write the gmsh mesh (.msh) there.
    periodic : bool
        Periodic face meshes (for the periodic Stokes mode).
    mirror : (bool, bool)
        Mesh only x <= L/2 (z <= L/2) of a cell symmetric in that plane
        (:meth:`UnitCell.mirror_planes`; ``cell`` mode Stokes with ``symmetry=True``).
    """
    from mpi4py import MPI

    from dragnet._compat import model_to_mesh

    comm = comm or MPI.COMM_WORLD
    mp = _resolve(params)
    check_meshable(cell)  # on every rank, before gmsh: a ValueError, not a meshing failure
    mirror = check_mirror(cell, mirror, periodic)
    tags = stats = None
    with gmsh_session() as gmsh:
        err = None
        if comm.rank == 0:
            try:
                # periodic: identical meshes on opposite faces (gmsh setPeriodic); the
                # dolfinx_mpc constraints need them (see stokes._solver._periodic_constraints)
                tags = build(gmsh.model, cell, periodic=periodic, mirror=mirror)
                stats = generate_mesh(gmsh.model, cell, mp)
                if msh_path is not None:
                    write_msh(gmsh, msh_path)
            except Exception as e:  # noqa: BLE001 - re-raised on every rank below
                err = e
        # the message, not the exception: one that does not pickle would fail the broadcast
        # on rank 0 and leave the other ranks waiting forever
        msg = comm.bcast(None if err is None else f"{type(err).__name__}: {err}", root=0)
        if msg is not None:
            what = getattr(cell, "params", cell)
            raise RuntimeError(f"meshing failed for {what}: {msg}") from err
        mesh, ct, ft = model_to_mesh(gmsh.model, comm, 0, gdim=3)
    tags, stats = comm.bcast((tags, stats), root=0)
    log.info("meshed %s: %d cells, %.2f s", cell.packing, stats.n_cells, stats.wall_time_s)
    return CellMesh(cell, mesh, ct, ft, tags, stats, mp, periodic, tags.mirror)


def write_msh(gmsh, path) -> Path:
    """Write the current gmsh model's mesh to ``path`` atomically."""
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    gmsh.write(str(tmp))
    os.replace(tmp, path)
    return path


def _resolve(params) -> MeshParams:
    if isinstance(params, MeshParams):
        return params
    try:
        return RESOLUTIONS[params]
    except KeyError:
        raise ValueError(f"resolution={params!r} is not one of {sorted(RESOLUTIONS)}") from None
