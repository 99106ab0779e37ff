"""Frozen result types of a Stokes solve."""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, replace

from dragnet.unitcells import MeshStats

__all__ = ["StokesParams", "SphereForce", "SolverInfo", "Timings", "StokesResult", "MODES"]

MODES = ("cell", "periodic")


def mirror_label(mirror) -> str:
    """``(on x = L/2, on z = L/2)`` as the records' text: ``"none"``, ``"x"``, ``"z"``, ``"xz"``."""
    return "".join(a for a, on in zip("xz", mirror, strict=True) if on) or "none"


#: Loosest relative tolerance of the iterative solver: a solution is refused when its true
#: relative residual exceeds max(1e-6, 100 × rtol), so up to here that limit stays 1e-6.
RTOL_MAX = 1e-8


@dataclass(frozen=True)
class StokesParams:
    """Physical and solver settings of a Stokes solve.

    Attributes
    ----------
    mode : {"cell", "periodic"}
        ``cell``: pressure ``dp`` on the inlet (y = 0), 0 on the outlet, zero tangential
        velocity on both (the exact mirror-plane condition, see :func:`solve`), symmetry on the
        lateral faces. ``periodic``: periodic in x, y, z, driven by a body force ``dp / L``.
    mu : float
        Dynamic viscosity [Pa·s].
    dp : float
        Pressure drop across the cell [Pa] (mean gradient ``dp / L`` in periodic mode).
    p_out : float
        Outlet pressure [Pa] (cell mode only; the inlet is at ``p_out + dp``). The forces on
        whole spheres (the small one included) do not depend on it; a piece cut by the inlet
        or outlet plane feels p_out on its open section too. The balance errors are datum-free
        (the force p_out (A_in − A_out) of a uniform pressure on the meshed sections is
        removed).
    solver : {"auto", "iterative", "direct"}
        ``iterative``: right-preconditioned GMRES with a block upper-triangular preconditioner
        (algebraic multigrid on the viscous block, the pressure mass matrix for the Schur
        complement; PETSc options prefix ``dragnet_iterative_``); ``direct``: MUMPS
        symmetric-indefinite LDL^T (half the work of LU on this symmetric saddle-point system);
        ``auto``: direct up to ``direct_max_dofs`` unknowns. Measured on one core
        (``benchmarks/bench_iterative.py``, 114k-265k unknowns): the iterative solver takes
        2-3.3 times MUMPS's CPU time (142-217 iterations at ``production-v1``) and half its
        memory. Periodic mode always runs the iterative solver (a direct solve of its nest
        system with a null space is not supported; ``direct`` there logs a warning).
    rtol : float
        Relative residual tolerance of the iterative solver, in (0, 1e-8] (the default gives the
        small sphere's drag within ~4e-9 relative of the direct solver's). Any solution whose
        true relative residual exceeds max(1e-6, 100 rtol) is refused.
    max_it : int
        Iteration cap of the iterative solver.
    direct_max_dofs : int
        Threshold of ``auto``. Up to the FCC ``production`` cells (400-430k unknowns) MUMPS
        out of core is about twice as fast at 1.4-1.5 GB; on the whole SC cells (540-670k) the
        iterative solver takes 1.7-1.9 GB against MUMPS's 2.4-2.7 GB (546-573k) in ~1.2 times
        its solve time (573k: 75 s against 62 s, 2026-12-22).
    out_of_core_dofs : int
        Above this many unknowns MUMPS keeps its factors on disk (out-of-core, ICNTL(22) = 1)
        in ``MUMPS_OOC_TMPDIR`` (default: :func:`tempfile.gettempdir`). The factors dominate
        the memory of a direct solve: on the 265k-unknown SC case the peak falls from 2.4 to
        1.4 GB for ~3 % more solve time, with the same solution to round-off
        (``benchmarks/bench_stokes.py``). 0: always; a huge number: never.
    symmetry : bool
        ``cell`` mode: solve only the part x <= L/2 (z <= L/2) of a cell that is symmetric
        in that plane (:meth:`dragnet.unitcells.UnitCell.mirror_planes`: the small sphere
        centred on it; a skeleton always is), with a symmetry condition there, and rebuild
        the whole cell's forces, flux and porosity by reflection (a cell on neither plane is
        solved whole; ``StokesResult.mirror`` says what was used). The same problem on half
        (a quarter of) the unknowns; the meshes differ from the whole cell's, so forces agree
        with it to the mesh error, not to round-off. Used by :func:`solve`; ignored by
        :func:`solve_mesh`, which takes the mesh as built. Not with ``periodic``.
    symmetric_storage : bool
        Direct solver: hand MUMPS the upper triangle only (PETSc SBAIJ, converted in place
        after assembly), whose values MUMPS reads without a copy in serial. The same
        factorisation and solution (to round-off) in 16 % less peak memory on a 573k-unknown
        SC cell (``benchmarks/mumps_memory.py``, ``results/mumps_ordering_memory.txt``);
        False keeps the full AIJ matrix.
    """

    mode: str = "cell"
    mu: float = 1.0e-3
    dp: float = 1.0
    p_out: float = 0.0
    solver: str = "auto"
    rtol: float = 2.0e-11
    max_it: int = 2000
    direct_max_dofs: int = 450_000
    out_of_core_dofs: int = 150_000
    symmetry: bool = False
    symmetric_storage: bool = True

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode={self.mode!r} is not one of {MODES}")
        if self.solver not in ("auto", "iterative", "direct"):
            raise ValueError(
                f"solver={self.solver!r} is not one of ('auto', 'iterative', 'direct')"
            )

        def real(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise ValueError(f"{name}={v!r} must be a real number")
            object.__setattr__(self, name, float(v))
            return float(v)

        mu = real("mu")
        if not (math.isfinite(mu) and mu > 0):
            raise ValueError(f"mu={mu!r} must be a finite viscosity > 0 Pa·s")
        rtol = real("rtol")
        # a looser rtol would loosen the refusal limit max(1e-6, 100 rtol) with it and let an
        # iterate far from converged through (rtol >= 1 stops GMRES at x = 0, "converged")
        if not (0 < rtol <= RTOL_MAX):
            raise ValueError(f"rtol={rtol!r} must be in (0, {RTOL_MAX:g}]")
        for name in ("dp", "p_out"):
            if not math.isfinite(real(name)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be finite (Pa)")
        for name in ("symmetry", "symmetric_storage"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} must be True or False")
        if self.mode == "periodic" and self.p_out != 0.0:
            raise ValueError(
                f"p_out={self.p_out!r} has no meaning in mode='periodic' (the pressure is the "
                "periodic fluctuation); leave it at 0"
            )
        if self.symmetry and self.mode == "periodic":
            raise ValueError("symmetry=True needs mode='cell' (periodic mode solves the cell)")
        for name, low in (("max_it", 1), ("direct_max_dofs", 0), ("out_of_core_dofs", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
                raise ValueError(f"{name}={v!r} must be an integer >= {low}")
            object.__setattr__(self, name, int(v))


@dataclass(frozen=True)
class SphereForce:
    """Hydrodynamic force on one sphere of the cell (its part inside the cell, all pieces).

    Attributes
    ----------
    name : str
        Physical-group name.
    F : tuple of float
        Force [N] by the variational (residual) form, incl. the cut correction. For a piece
        open on a cell face, the x and z components include the reaction of that face's
        constraint at the piece's rim nodes (an O(h) term that depends on ``p_out``); they
        cancel between the pieces of a whole physical sphere and never enter F_y.
    F_surface : tuple of float
        Force [N] by the raw surface integral of σ·n, incl. the cut correction (diagnostic).
    cut_correction : float
        y-force [N] added to both forces: in ``cell`` mode ΔP/2 × the sections cut by the
        inlet/outlet planes (SPEC §2; see :mod:`dragnet.stokes._solver`); in ``periodic``
        mode the mean-gradient force ΔP/L × the sphere's volume in the cell.
    fraction : float
        Fraction of the sphere inside the cell.
    """

    name: str
    F: tuple[float, float, float]
    F_surface: tuple[float, float, float]
    cut_correction: float
    fraction: float


@dataclass(frozen=True)
class SolverInfo:
    """What the linear solver did.

    Attributes
    ----------
    kind : str
        ``iterative`` or ``direct``.
    ksp : str
        PETSc KSP/PC description.
    iterations : int
        Krylov iterations (1 for direct).
    residual : float
        Final relative residual ‖b − Ax‖ / ‖b‖ (computed, not the preconditioned norm).
    converged_reason : int
        PETSc converged reason (> 0: converged).
    """

    kind: str
    ksp: str
    iterations: int
    residual: float
    converged_reason: int


@dataclass(frozen=True)
class Timings:
    """Wall times [s] of the steps of one solve."""

    mesh: float
    assemble: float
    solve: float
    forces: float
    total: float


@dataclass(frozen=True)
class StokesResult:
    """Result of :func:`dragnet.stokes.solve`.

    Attributes
    ----------
    packing : str
        Packing of the cell.
    params : StokesParams
        Settings used.
    forces : tuple of SphereForce
        One per physical sphere (large spheres, then ``small``).
    face_forces : dict
        Face name -> force [N] of the fluid on that face, ∫ σ n_s dS with n_s = −n_f the
        face's normal out of the solid side (the convention of the spheres; a reaction of the
        symmetry or tangential constraint).
    flux : float
        Volumetric flux through the outlet [m³/s].
    superficial_velocity : float
        flux / L² [m/s].
    permeability : float
        k = μ U L / ΔP [m²].
    balance_error : float
        |Σ F_y(surface integral) − ΔP L²| / (ΔP L²).
    balance_error_variational : float
        The same for the variational forces: zero to solver tolerance, plus
        ``balance_error_faces``.
    balance_error_faces : float
        The part of ``balance_error_variational`` set by the geometry (cell mode): the
        variational forces add up to ΔP times the meshed inlet's fluid area, and each cut
        section gets ΔP/2 × its own face's meshed section area, so when the inlet and outlet
        meshes approximate the cut circles differently (e.g. an edge straightened at a rim)
        the sum misses ΔP·L² by ``|A_in − A_out| / (2 L²)`` (measured up to ~4e-5).
    porosity : float
        Porosity of the meshed geometry incl. the small sphere.
    n_dofs : int
        Degrees of freedom of the P2/P1 spaces (velocity + pressure); in periodic mode they
        include the slave dofs that the periodic constraint eliminates. With mirror planes,
        those of the meshed part (as ``mesh``, ``solver`` and ``fields``); forces, face
        forces, flux, porosity and balances are the whole cell's.
    mesh : MeshStats
        Mesh statistics.
    mesh_params : dict
        The mesh settings (``dataclasses.asdict`` of MeshParams).
    solver : SolverInfo
        Linear-solver report.
    timings : Timings
        Wall times.
    versions : dict
        Versions of dolfinx, PETSc, gmsh, ... (provenance).
    n_ranks : int
        MPI ranks.
    L : float
        Cell side [m].
    mirror : tuple of bool
        Whether the solve used the mirror planes x = L/2 and z = L/2: those of the mesh
        (``CellMesh.mirror``; :func:`solve` builds it with the cell's planes when
        ``StokesParams.symmetry``).
    fields : tuple or None
        ``(u, p)`` dolfinx Functions when solved with ``keep_fields=True``.
    """

    packing: str
    params: StokesParams
    forces: tuple[SphereForce, ...]
    face_forces: dict
    flux: float
    superficial_velocity: float
    permeability: float
    balance_error: float
    balance_error_variational: float
    porosity: float
    n_dofs: int
    mesh: MeshStats
    mesh_params: dict
    solver: SolverInfo
    timings: Timings
    versions: dict = field(repr=False)
    n_ranks: int = 1
    L: float = 0.01
    balance_error_faces: float = 0.0
    fields: tuple | None = field(default=None, repr=False, compare=False)
    mirror: tuple = (False, False)

    def force(self, name: str) -> SphereForce:
        """The force on sphere ``name``."""
        for f in self.forces:
            if f.name == name:
                return f
        raise KeyError(f"no sphere named {name!r}; spheres: {[f.name for f in self.forces]}")

    @property
    def mirror_label(self) -> str:
        """The mirror planes used as text: ``"none"`` (whole cell), ``"x"``, ``"z"``, ``"xz"``."""
        return mirror_label(self.mirror)

    @property
    def total_force(self) -> float:
        """Reference total force on the packing, ΔP·L² [N]."""
        return self.params.dp * self.L**2

    @property
    def small_drag(self) -> float:
        """y-force on the small sphere [N] (variational form)."""
        return self.force("small").F[1]

    def normalized(self, force: float) -> float:
        """``force`` / (ΔP L²); NaN without a pressure drop (ΔP = 0)."""
        total = self.total_force
        return force / total if total else float("nan")

    @property
    def small_drag_normalized(self) -> float:
        """Small-sphere drag / (ΔP L²) (NaN when ΔP = 0)."""
        return self.normalized(self.small_drag)

    @property
    def small_drag_surface_normalized(self) -> float:
        """Small-sphere drag by the raw surface integral / (ΔP L²) (a diagnostic)."""
        return self.normalized(self.force("small").F_surface[1])

    def diagnostics(self) -> dict:
        """The accuracy and cost figures that go with every stored force (plain JSON scalars).

        Keys: ``flux`` [m³/s], ``permeability`` [m²], ``balance_error`` (surface integral) and
        ``balance_error_variational`` (relative to ΔP·L²), ``n_cells``, ``n_dofs``,
        ``iterations``, ``residual`` and ``solver`` (the KSP type). Shared by the CLI's JSON
        and the dataset records, so that both carry the same figures under the same names.
        """
        return {
            "flux": float(self.flux),
            "permeability": float(self.permeability),
            "balance_error": float(self.balance_error),
            "balance_error_variational": float(self.balance_error_variational),
            "n_cells": int(self.mesh.n_cells),
            "n_dofs": int(self.n_dofs),
            "iterations": int(self.solver.iterations),
            "residual": float(self.solver.residual),
            "solver": self.solver.ksp,
        }

    def to_dict(self) -> dict:
        """Plain-JSON representation."""
        d = asdict(replace(self, fields=None))
        d.pop("fields")
        d["small_drag"] = self.small_drag if any(f.name == "small" for f in self.forces) else None
        d["small_drag_normalized"] = (
            self.small_drag_normalized if d["small_drag"] is not None else None
        )
        return d
