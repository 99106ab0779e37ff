"""The columns of a dataset record and of the consolidated CSV (name, type, unit, meaning)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Column", "SCHEMA", "COLUMNS", "RECORD_VERSION", "schema_markdown"]

#: Version of the record layout; stored in every record file. 2 added ``mirror`` (records of
#: version 1 were all solved on the whole cell), 3 ``reflected_from`` and ``reflection``
#: (records of earlier versions were all solved).
RECORD_VERSION = 3


@dataclass(frozen=True)
class Column:
    """One column of the dataset.

    Attributes
    ----------
    name : str
        Column name (CSV header, record key).
    dtype : {"str", "float", "int"}
        Type of the value. Empty in the CSV (``None`` in a record) when not available, e.g.
        the solver outputs of a failed case.
    unit : str
        SI unit, ``"-"`` for dimensionless numbers, ``""`` for text.
    description : str
        Meaning.
    """

    name: str
    dtype: str
    unit: str
    description: str


_COLUMNS = (
    Column(
        "case_id",
        "str",
        "",
        "stable case identifier `PACKING-dD-xX-yY-zZ` (metres, 0.1 µm), "
        "or the `case_id` of a cases CSV",
    ),
    Column("packing", "str", "", "skeleton packing: SC, BCC or FCC"),
    Column("d", "float", "m", "small-sphere diameter"),
    Column("x", "float", "m", "small-sphere centre, x (cell `[0, L]^3`)"),
    Column("y", "float", "m", "small-sphere centre, y (the mean-flow direction)"),
    Column("z", "float", "m", "small-sphere centre, z"),
    Column("d_over_D", "float", "-", "d / D, D = twice the touching large-sphere radius"),
    Column(
        "porosity",
        "float",
        "-",
        "porosity of the designed cell: ideal touching skeleton "
        "(no contact necks) with the small sphere counted as solid (a DEM code's view)",
    ),
    Column(
        "porosity_skeleton",
        "float",
        "-",
        "porosity of the designed skeleton without the small sphere",
    ),
    Column(
        "porosity_mesh",
        "float",
        "-",
        "fluid volume of the mesh / L³ (meshed geometry with contact necks, small sphere included)",
    ),
    Column(
        "dx",
        "float",
        "m",
        "signed offset x(small) − x(nearest large centre); the nearest "
        "centre may be a periodic image outside the cell; among centres equally near (within "
        "1e-12 L; common on the grid) the first of the cell's lattice list "
        "(UnitCell.nearest_large)",
    ),
    Column("dy", "float", "m", "signed offset y(small) − y(nearest large centre)"),
    Column("dz", "float", "m", "signed offset z(small) − z(nearest large centre)"),
    Column(
        "cgm_v",
        "float",
        "-",
        "CGM-V drag share of the small sphere (its volume / the solid volume of the cell)",
    ),
    Column(
        "cgm_s",
        "float",
        "-",
        "CGM-S drag share of the small sphere (its surface / the solid surface of the cell)",
    ),
    Column(
        "faxen",
        "float",
        "-",
        "Faxén drag of the small sphere on the skeleton-only flow, 3πμd(u + d²/24 ∇²u) / (ΔP L²) "
        "(`dragnet.faxen`; derived at consolidation from the shipped skeleton fields, which "
        "have the cell's symmetries, so image cells get equal values; negative in the eddies "
        "by the SC contacts, where the FEM drag is too; empty for failed cases)",
    ),
    Column(
        "fem_drag",
        "float",
        "-",
        "resolved drag share: F_y of the small sphere "
        "(variational form) / (ΔP L²); directly comparable with cgm_v and cgm_s",
    ),
    Column(
        "fem_drag_surface",
        "float",
        "-",
        "the same from the raw surface integral of σ·n (diagnostic)",
    ),
    Column("fem_fx", "float", "N", "force of the fluid on the small sphere, x (variational)"),
    Column("fem_fy", "float", "N", "force on the small sphere, y (along the mean flow)"),
    Column("fem_fz", "float", "N", "force on the small sphere, z"),
    Column(
        "balance_error",
        "float",
        "-",
        "|Σ F_y(surface integral) over all spheres − ΔP L²| / (ΔP L²): mesh-resolution indicator",
    ),
    Column(
        "balance_error_variational",
        "float",
        "-",
        "the same for the variational forces: solver tolerance plus the mismatch of the "
        "meshed inlet and outlet sections (up to ~4e-5, see StokesResult.balance_error_faces)",
    ),
    Column("flux", "float", "m³/s", "volumetric flux through the outlet"),
    Column("permeability", "float", "m²", "k = μ U L / ΔP with U = flux / L²"),
    Column(
        "n_cells", "int", "", "tetrahedra of the mesh (of the reduced cell when mirror is not none)"
    ),
    Column("n_dofs", "int", "", "unknowns (P2 velocity + P1 pressure) of that mesh"),
    Column("iterations", "int", "", "Krylov iterations (1 for the direct solver)"),
    Column("residual", "float", "-", "final relative residual ‖b − Ax‖ / ‖b‖"),
    Column("solver", "str", "", "linear solver (PETSc KSP + PC)"),
    Column(
        "wall_time_s",
        "float",
        "s",
        "wall time of the case: geometry, mesh, solve, forces (of the reduced cell when "
        "mirrored; of writing the mirror image, not of the solve, when `reflected_from` is set)",
    ),
    Column(
        "mode",
        "str",
        "",
        "boundary conditions: `cell` (pressure inlet/outlet, symmetric "
        "lateral faces) or `periodic`",
    ),
    Column(
        "resolution",
        "str",
        "",
        "named mesh resolution (coarse, production, fine, fast, production-v2, production-v1; "
        "custom otherwise)",
    ),
    Column(
        "mirror",
        "str",
        "",
        "mirror planes of the solve: `none` (the whole cell), `x`, `z` or `xz` (the cell reduced "
        "by the plane x = L/2, z = L/2 or both, through which the small sphere is centred, and "
        "the forces rebuilt by reflection: `dragnet generate --symmetry`); empty when failed",
    ),
    Column(
        "reflected_from",
        "str",
        "",
        "`case_id` of the solved cell this row is an image of (`dragnet generate --reflect`: "
        "a symmetry of the problem, `reflection`, maps that cell and its Stokes flow onto this "
        "one, so its FEM values stand for this cell, the transverse forces and mirror planes "
        "mapped; the geometric columns are computed for this cell); empty for a cell solved "
        "itself",
    ),
    Column(
        "reflection",
        "str",
        "",
        "the map of `reflected_from`: `xz` (x <-> z swap: `fem_fx` <-> `fem_fz`, mirror planes "
        "x <-> z), `y` (mirror image in y = L/2 with the flow reversed: `fem_fx`, `fem_fz` "
        "negated) or `xz+y` (both); empty for a cell solved itself",
    ),
    Column(
        "clearance",
        "float",
        "m",
        "smallest allowed gap between the small sphere and a large sphere or neck (half of it "
        "to a cell face, the gap to the mirror image)",
    ),
    Column("L", "float", "m", "cell side"),
    Column("dp", "float", "Pa", "pressure drop ΔP across the cell"),
    Column("mu", "float", "Pa s", "dynamic viscosity μ"),
    Column("mesh_params", "str", "", "mesh settings (JSON of `MeshParams`)"),
    Column("versions", "str", "", "versions of dragnet, dolfinx, PETSc, gmsh, numpy... (JSON)"),
    Column("status", "str", "", "`ok`, or `failed` (then the solver columns are empty)"),
    Column("error", "str", "", "error message of a failed case (empty when ok)"),
    Column("started", "str", "", "start of the case (UTC, ISO 8601)"),
    Column("finished", "str", "", "end of the case (UTC, ISO 8601)"),
    Column(
        "worker",
        "str",
        "",
        "host:pid of the process that solved the case (of the sweep itself for the records it "
        "writes for a dead worker or a task error)",
    ),
)

#: Column name -> :class:`Column`, in CSV order.
SCHEMA: dict[str, Column] = {c.name: c for c in _COLUMNS}
#: Column names in CSV order.
COLUMNS: tuple[str, ...] = tuple(SCHEMA)


def schema_markdown() -> str:
    """The schema as a Markdown table (the one in ``data/README.md``)."""

    def esc(s: str) -> str:
        return s.replace("|", "\\|")

    lines = ["| column | type | unit | meaning |", "|---|---|---|---|"]
    for c in _COLUMNS:
        lines.append(f"| `{c.name}` | {c.dtype} | {c.unit or ''} | {esc(c.description)} |")
    return "\n".join(lines) + "\n"
