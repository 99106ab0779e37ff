"""gmsh OCC geometry and mesh of a unit cell's fluid domain.

Follows dolfinx's gmsh demo: :func:`build` adds the geometry and physical groups to a gmsh
model and returns the tags; :func:`generate_mesh` meshes it; :func:`mesh_cell` does both
(on rank 0 only) and hands the mesh to dolfinx.
"""

from __future__ import annotations

import logging
import math
import numbers
import time
from dataclasses import dataclass, field, replace
from itertools import combinations

import numpy as np

from ._cell import FACES, UnitCell, touching_radius

__all__ = [
    "MeshParams",
    "RESOLUTIONS",
    "CellTags",
    "MeshStats",
    "build",
    "set_size_field",
    "generate_mesh",
    "gmsh_session",
]

log = logging.getLogger(__name__)


#: gmsh 2-D algorithms: MeshAdapt, Automatic, Delaunay, Frontal-Delaunay, BAMG, DelQuad
_ALGORITHMS_2D = (1, 2, 5, 6, 7, 8)
#: gmsh 3-D algorithms: Delaunay, initial mesh only, Frontal, MMG3D, R-tree, HXT
_ALGORITHMS_3D = (1, 3, 4, 7, 9, 10)


@dataclass(frozen=True)
class MeshParams:
    """Mesh-size settings. Lengths relative to L unless stated; ``scale`` multiplies all sizes.

    Attributes
    ----------
    order : int
        Geometry (and mesh) order: 2 gives curved 10-node tetrahedra.
    h_bulk : float
        Largest element size / L, away from every surface.
    h_large : float
        Element size / L on the large spheres.
    small_n : float
        Elements per small-sphere diameter (h_small = d / small_n, capped by h_large).
    growth : float
        Size gradient: size grows by ``growth`` × distance away from a sphere.
    gap_n : float
        Elements across a narrow gap of the skeleton (two large spheres, or a sphere and its
        mirror image); the near-contact fluid is almost stagnant, so one suffices.
    gap_n_small : float
        Elements across a gap between the small sphere and a neighbour.
    h_min : float
        Floor of the gap sizes / L.
    scale : float
        Global factor on the whole size field, the growth term included (``h + growth·dist``
        becomes ``scale·(h + growth·dist)``): ``scale`` < 1 refines the mesh uniformly into a
        geometrically similar one (the levels of a convergence study).
    algorithm3d : int
        gmsh 3-D algorithm (1 = Delaunay, reproducible single-threaded; 10 = HXT, faster but
        not reproducible run to run). Delaunay is tried when another one fails.
    threads : int
        gmsh threads. 1 (default) makes meshes reproducible.
    algorithm2d : int
        gmsh 2-D algorithm (6 = Frontal-Delaunay, 5 = Delaunay: cheaper, slightly fewer
        surface triangles).
    lc_integration_precision : float
        gmsh ``Mesh.LcIntegrationPrecision``: relative accuracy of the integral of the size
        field along the curves that places the 1-D nodes (gmsh's default 1e-9 spends ~2 s per
        cell on the analytic field; 1e-3 moves the nodes by far less than an element).
    packing_scale : tuple of (str, float)
        Extra factor on ``scale`` per packing, e.g. ``(("FCC", 0.8),)``: the packings converge
        at different rates (FCC slowest). Empty (default): 1 for all.
    packing_h_large : tuple of (str, float)
        Extra factor on ``h_large`` per packing, e.g. ``(("FCC", 0.5),)``: the drag in the
        FCC throats is set by the mesh on the large spheres
        (``benchmarks/results/mesh_sensitivity_fcc_*.txt``). Empty (default): 1 for all.
        :meth:`for_packing` folds both per-packing factors into plain settings.
    """

    order: int = 2
    h_bulk: float = 0.1
    h_large: float = 0.05
    small_n: float = 6.0
    growth: float = 0.3
    gap_n: float = 1.0
    gap_n_small: float = 2.0
    h_min: float = 0.004
    scale: float = 1.0
    algorithm3d: int = 1
    threads: int = 1
    algorithm2d: int = 6
    lc_integration_precision: float = 1e-9
    packing_scale: tuple = ()
    packing_h_large: tuple = ()

    def __post_init__(self):
        def integer(v) -> bool:
            return isinstance(v, numbers.Integral) and not isinstance(v, bool)

        for name, allowed in (
            ("order", (1, 2)),
            ("algorithm3d", _ALGORITHMS_3D),
            ("algorithm2d", _ALGORITHMS_2D),
        ):
            v = getattr(self, name)
            if not integer(v) or v not in allowed:
                raise ValueError(f"{name}={v!r} must be one of {sorted(allowed)}")
            object.__setattr__(self, name, int(v))
        if not integer(self.threads) or self.threads < 1:
            raise ValueError(f"threads={self.threads!r} must be an integer >= 1")
        object.__setattr__(self, "threads", int(self.threads))
        for name in (
            "h_bulk",
            "h_large",
            "small_n",
            "growth",
            "gap_n",
            "gap_n_small",
            "h_min",
            "scale",
        ):
            v = getattr(self, name)
            real = isinstance(v, numbers.Real) and not isinstance(v, bool)
            if not (real and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}={v!r} must be a finite number > 0")
            object.__setattr__(self, name, v if isinstance(v, int | float) else float(v))
        v = self.lc_integration_precision
        real = isinstance(v, numbers.Real) and not isinstance(v, bool)
        if not (real and math.isfinite(v) and 0 < v < 1):
            raise ValueError(f"lc_integration_precision={v!r} must be in (0, 1)")
        for name in ("packing_scale", "packing_h_large"):
            object.__setattr__(self, name, _packing_factors(name, getattr(self, name)))

    def scale_for(self, packing: str) -> float:
        """``scale`` times the ``packing_scale`` factor of ``packing``."""
        return self.scale * dict(self.packing_scale).get(packing, 1.0)

    def for_packing(self, packing: str) -> MeshParams:
        """The plain settings a cell of ``packing`` is meshed with (per-packing factors folded).

        Two settings mesh a cell of ``packing`` alike exactly when these are equal.
        """
        return replace(
            self,
            scale=self.scale_for(packing),
            h_large=self.h_large * dict(self.packing_h_large).get(packing, 1.0),
            packing_scale=(),
            packing_h_large=(),
        )

    def refined(self, factor: float) -> MeshParams:
        """The same settings with the whole size field multiplied by ``factor``."""
        return replace(self, scale=self.scale * factor)


def _packing_factors(name: str, value) -> tuple:
    """``value`` as validated ``((packing, factor), ...)``.

    Lists read back from JSON become tuples: equal settings compare and hash equal.
    """
    try:
        ps = tuple((str(k), float(f)) for k, f in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be (packing, factor) pairs") from None
    for k, f in ps:
        if k not in ("SC", "BCC", "FCC") or not (math.isfinite(f) and f > 0):
            raise ValueError(
                f"{name} entry ({k!r}, {f!r}): the packing must be SC, BCC or FCC "
                "and the factor a finite number > 0"
            )
    if len({k for k, _ in ps}) != len(ps):
        raise ValueError(f"{name}={value!r} names a packing twice")
    return ps


#: Named resolutions, all chosen with ``benchmarks/convergence_study.py`` (geometrically similar
#: levels; ``benchmarks/results/convergence-similar/`` and ``convergence-fast-similar/``).
#: ``production-v1``: the first production setting (a coarse skeleton, a fine small sphere;
#: median estimated error of the small-sphere drag 2.0 %, worst 8.2 %, FCC); the datasets of
#: sessions 1-6 were computed with it (``data/sweeps/table51``, ``random_holdout``,
#: ``random_select``), and ``coarse``/``fine`` are it scaled by 1.6/0.6 (the test meshes).
#: ``fast``: finer skeleton surfaces (the pore throats set the flow around the small sphere),
#: coarser grading away from the spheres and across the near-contact gaps, cheaper 1-D and
#: 2-D meshing (median 1.27 %, worst 5.16 %, FCC). ``production-v2`` (``production`` until
#: the recompute of 2026-12; ``data/v2/``, ``data/sweeps/*-v2``): ``fast`` refined by 1/1.2
#: on SC and FCC (that study's 0.83x level there, 1x on BCC: 0.84 % median, 2.40 % worst),
#: and ``h_large`` halved on FCC: without it (the setting of 2026-12-17, ``convergence-
#: production/``: median 0.87 %, SC and BCC <= 1.33 %, FCC 3.0-4.9 %) the FCC drags still rose
#: 0.5-1 % per 1.2x refinement, set by the mesh on the large spheres around the throats
#: (``mesh_sensitivity_fcc_*.txt``); with it, FCC 0.06-0.56 % (all 11 cases: median 0.32 %,
#: worst 1.04 %; ``benchmarks/results/convergence-production-current.md``, estimated with the
#: effective refinement ratios, four levels where three gave no usable order).
#: SC and BCC are meshed as before (:meth:`MeshParams.for_packing`), so their records stand.
_PRODUCTION_V1 = MeshParams(
    h_bulk=0.15, h_large=0.08, gap_n=0.7, h_min=0.01, small_n=8.0, growth=0.25
)
_FAST = MeshParams(
    h_bulk=0.15,
    h_large=0.06,
    gap_n=0.5,
    h_min=0.01,
    small_n=8.0,
    growth=0.35,
    algorithm2d=5,
    lc_integration_precision=1e-3,
)
_PRODUCTION_V2 = replace(
    _FAST, packing_scale=(("SC", 1 / 1.2), ("FCC", 1 / 1.2)), packing_h_large=(("FCC", 0.5),)
)
#: ``production``: ``production-v2`` with ``h_large`` x 0.5 on SC and x 0.6 on BCC (FCC
#: unchanged, so its records stand), named ``production-next`` while the SC and BCC cases of
#: the datasets were recomputed (``data/sweeps/*-v3``; ``scripts/recompute_production_next.sh``).
#: Refining the large spheres' mesh alone (``benchmarks/skeleton_resolution.py``,
#: ``benchmarks/results/skeleton_resolution.txt``) showed the ``production-v2`` small-sphere
#: drags low by 0.5-1.35 % (SC) and up to 0.84 % (BCC) on the convergence study's cases, and up
#: to 2.1 % on BCC grid cases (``benchmarks/results/compare_production_next.txt``), an error
#: that the geometrically similar levels of that study miss (it cancels against the small
#: sphere's); at these factors it is at most ~0.4 %. The surface-integral balance of the
#: skeleton-only cells is 0.39 % (SC) and 0.32 % (BCC) at these factors against 1.09 % and
#: 0.73 % (``benchmarks/results/surface_balance_h_large.txt``; grid cases with a small sphere
#: reach ~1.05x their skeleton's). Cost: about twice the unknowns of a grid case.
_PRODUCTION = replace(_PRODUCTION_V2, packing_h_large=(("BCC", 0.6), ("FCC", 0.5), ("SC", 0.5)))
RESOLUTIONS = {
    "coarse": _PRODUCTION_V1.refined(1.6),
    "production": _PRODUCTION,
    "fine": _PRODUCTION_V1.refined(0.6),
    "fast": _FAST,
    "production-v2": _PRODUCTION_V2,
    "production-v1": _PRODUCTION_V1,
}


@dataclass(frozen=True)
class CellTags:
    """Physical-group tags of a built cell.

    Attributes
    ----------
    fluid : int
        Volume tag of the fluid.
    spheres : dict
        Sphere name -> surface physical tag (all pieces of a cut sphere share it).
    faces : dict
        Face name (inlet, outlet, x0, x1, z0, z1) -> surface physical tag.
    surfaces : dict
        Physical tag -> gmsh surface entity tags.
    mirror : tuple of bool
        Whether the domain is cut at the mirror planes x = L/2 and z = L/2
        (:meth:`UnitCell.mirror_planes`): then ``x1`` (``z1``) names that plane, a symmetry
        plane like the lateral faces, and the spheres beyond it are not meshed.
    """

    fluid: int
    spheres: dict[str, int]
    faces: dict[str, int]
    surfaces: dict[int, list[int]] = field(repr=False)
    mirror: tuple = (False, False)

    def extent(self, L: float) -> tuple[float, float, float]:
        """The meshed box ``[0, ex] × [0, L] × [0, ez]`` of a cell of side L [m]."""
        return (L / 2 if self.mirror[0] else L, L, L / 2 if self.mirror[1] else L)

    @property
    def names(self) -> dict[int, str]:
        """Physical tag -> name."""
        out = {t: n for n, t in self.spheres.items()}
        out.update({t: n for n, t in self.faces.items()})
        out[self.fluid] = "fluid"
        return out


@dataclass(frozen=True)
class MeshStats:
    """Statistics of a generated mesh.

    Attributes
    ----------
    n_nodes, n_cells : int
        Mesh nodes (incl. high-order) and tetrahedra.
    order : int
        Element order.
    h_min, h_max : float
        Shortest and longest tetrahedron edge [m] (vertices only).
    quality_min, quality_mean : float
        Shape quality 6√2·V/ℓ_rms³ of the straight tetrahedra (1 regular, 0 flat).
    fluid_volume : float
        Meshed fluid volume [m³] (curved elements).
    geometric_volume : float
        Fluid volume of the OCC geometry [m³].
    wall_time_s : float
        Meshing time [s].
    n_straightened : int
        Curved cells that came out inverted and were straightened.
    """

    n_nodes: int
    n_cells: int
    order: int
    h_min: float
    h_max: float
    quality_min: float
    quality_mean: float
    fluid_volume: float
    geometric_volume: float
    wall_time_s: float
    n_straightened: int = 0


_FACE_TAG0 = 1
_SPHERE_TAG0 = 100
_FLUID_TAG = 1000
_NECK_OVERLAP = 0.0  # × neck radius
_MIN_GAP = 1e-4  # × L: smallest gap between large spheres that build() meshes without necks


def check_meshable(cell: UnitCell) -> None:
    """Refuse a skeleton :func:`build` cannot mesh (raises ``ValueError``).

    Touching or nearly touching large spheres without necks: ``contact="none"`` on a touching
    skeleton, or a radius a hair below touching.
    """
    L = cell.L
    rt = touching_radius(cell.params.packing, L)
    gap = 2 * (rt - cell.large[0].radius)
    if not cell.necks and gap < _MIN_GAP * L:
        # point contacts or a gap of a few nanometres: the OCC boolean fails or gmsh cannot
        # fill the gap (contact='none' is for skeletons without contacts)
        raise ValueError(
            f"the large spheres of this {cell.params.packing} cell touch or nearly touch "
            f"(gap {gap:.3g} m, at least {_MIN_GAP:g} L = {_MIN_GAP * L:.3g} m meshable) "
            f"with contact={cell.params.contact!r}: use contact='neck' or 'shrink', or a "
            f"skeleton_radius below {rt - _MIN_GAP * L / 2:.6g} m"
        )


def check_mirror(cell: UnitCell, mirror, periodic: bool = False) -> tuple[bool, bool]:
    """Validated mirror planes (x, z) for :func:`build`: the cell must be symmetric there."""
    mirror = tuple(mirror)
    if len(mirror) != 2 or not all(isinstance(m, bool | np.bool_) for m in mirror):
        raise ValueError(f"mirror={mirror!r} must be two booleans (the x and z planes)")
    mirror = tuple(bool(m) for m in mirror)
    if any(mirror):
        if periodic:
            raise ValueError("mirror planes and periodic faces exclude each other")
        sym = cell.mirror_planes()
        for k, (want, ok) in enumerate(zip(mirror, sym, strict=True)):
            if want and not ok:
                raise ValueError(
                    f"the cell is not symmetric in the plane {'xz'[k]} = L/2 (small sphere "
                    "off it): it cannot be reduced there"
                )
    return mirror


def build(model, cell: UnitCell, periodic: bool = False, mirror=(False, False)) -> CellTags:
    """Add the OCC geometry of the fluid domain of ``cell`` and its physical groups to ``model``.

    Every sphere gets its own physical group named after it (``small`` for the small sphere;
    pieces of a cut sphere and its contact necks share it), each face one group (``inlet``,
    ``outlet``, ``x0``, ``x1``, ``z0``, ``z1``) and the fluid the volume group ``fluid``.

    Parameters
    ----------
    model : gmsh.model
        An initialised gmsh model (``gmsh.model``).
    cell : UnitCell
        The cell.
    periodic : bool
        Make the meshes of opposite faces identical (gmsh ``setPeriodic``), as the periodic
        Stokes mode needs.
    mirror : (bool, bool)
        Mesh only the part x <= L/2 (z <= L/2) of a cell symmetric in that plane; the plane
        becomes the face ``x1`` (``z1``). Not with ``periodic``.

    Returns
    -------
    CellTags
    """
    L = cell.L
    check_meshable(cell)
    mirror = check_mirror(cell, mirror, periodic)
    ext = (L / 2 if mirror[0] else L, L, L / 2 if mirror[1] else L)
    occ = model.occ
    box = occ.addBox(0, 0, 0, *ext)
    tools = []
    for s in cell.large:
        body = [(3, occ.addSphere(*s.center, s.radius))]
        necks = [n for n in cell.necks if n.owner == s.name]
        if necks:
            # Fuse each sphere with its half-necks first: the tangent point of two touching
            # spheres is then inside the necks, and neighbours meet on a shared flat disk
            # (a configuration OCC's booleans handle, unlike the bare point contact).
            cyl = []
            for n in necks:
                overlap = _NECK_OVERLAP * n.radius  # starts just past the contact plane
                length = 3 * n.height + overlap  # reaches well inside the owner
                start = n.point - n.axis * overlap
                vec = n.axis * length
                if periodic and vec[np.flatnonzero(np.abs(vec) > 1e-12 * L)[0]] < 0:
                    # the same solid with its axis pointing "up": OCC then puts the seam of
                    # every neck cylinder at the same angle, so the neck circles on opposite
                    # faces are translates of each other (vertices included), as setPeriodic
                    # needs (SC necks through the faces)
                    start, vec = start + vec, -vec
                cyl.append((3, occ.addCylinder(*start, *vec, n.radius)))
            body, _ = occ.fuse(body, cyl)
        tools.extend(body)
    if cell.small is not None:
        tools.append((3, occ.addSphere(*cell.small.center, cell.small.radius)))
    out, _ = occ.cut([(3, box)], tools)
    occ.synchronize()
    vols = [t for d, t in out if d == 3]
    if not vols:
        raise RuntimeError("the OCC cut left no fluid volume")

    surf_owner: dict[int, str] = {}
    for _, s in model.getBoundary([(3, v) for v in vols], combined=True, oriented=False):
        surf_owner[s] = _classify_surface(model, s, cell, ext)
    names_faces = list(FACES)
    sphere_names = [s.name for s in cell.large] + (["small"] if cell.small else [])
    faces, spheres, surfaces = {}, {}, {}
    for k, name in enumerate(names_faces):
        ents = sorted(s for s, o in surf_owner.items() if o == name)
        if not ents:
            raise RuntimeError(f"face '{name}' has no surface after the boolean cut")
        tag = _FACE_TAG0 + k
        model.addPhysicalGroup(2, ents, tag)
        model.setPhysicalName(2, tag, name)
        faces[name], surfaces[tag] = tag, ents
    for k, name in enumerate(sphere_names):
        ents = sorted(s for s, o in surf_owner.items() if o == name)
        if not ents:
            continue  # a sphere entirely outside the fluid cannot happen for valid cells
        tag = _SPHERE_TAG0 + k
        model.addPhysicalGroup(2, ents, tag)
        model.setPhysicalName(2, tag, name)
        spheres[name], surfaces[tag] = tag, ents
    model.addPhysicalGroup(3, vols, _FLUID_TAG)
    model.setPhysicalName(3, _FLUID_TAG, "fluid")
    if periodic:
        for lo_name, hi_name, axis in (("x0", "x1", 0), ("inlet", "outlet", 1), ("z0", "z1", 2)):
            lo_s, hi_s = surfaces[faces[lo_name]], surfaces[faces[hi_name]]
            if len(lo_s) != len(hi_s):
                raise RuntimeError(f"faces {lo_name}/{hi_name} differ: {lo_s} vs {hi_s}")
            shift = np.zeros(3)
            shift[axis] = L
            key = lambda t: tuple(np.round(model.occ.getCenterOfMass(2, t), 9))  # noqa: E731
            lo_s = sorted(lo_s, key=lambda t: key(t)[:axis] + key(t)[axis + 1 :])
            hi_s = sorted(hi_s, key=lambda t: key(t)[:axis] + key(t)[axis + 1 :])
            affine = np.eye(4)
            affine[:3, 3] = shift
            model.mesh.setPeriodic(2, hi_s, lo_s, affine.ravel().tolist())
    return CellTags(_FLUID_TAG, spheres, faces, surfaces, mirror)


def _classify_surface(model, s: int, cell: UnitCell, ext=None) -> str:
    """Owner of a boundary surface: a face name or a sphere name (``ext``: the box)."""
    L = cell.L
    ext = (L, L, L) if ext is None else ext
    kind = model.getType(2, s)
    xmin, ymin, zmin, xmax, ymax, zmax = model.getBoundingBox(2, s)
    lo, hi = np.array([xmin, ymin, zmin]), np.array([xmax, ymax, zmax])
    if kind == "Plane":
        for name, (axis, frac) in FACES.items():
            mid = 0.5 * (lo[axis] + hi[axis])  # OCC pads bounding boxes by ~1e-7
            if hi[axis] - lo[axis] < 1e-4 * L and abs(mid - frac * ext[axis]) < 1e-4 * L:
                return name
        raise RuntimeError(f"plane surface {s} is not on a cell face (bbox {lo}, {hi})")
    # a point on the surface: its parametric centre (inside the trimmed patch for OCC faces
    # is not guaranteed, but the untrimmed sphere/cylinder carries the same centre and radius)
    umin, umax = model.getParametrizationBounds(2, s)
    pt = np.array(model.getValue(2, s, [(umin[0] + umax[0]) / 2, (umin[1] + umax[1]) / 2]))
    if kind == "Sphere":
        cands = [(s_.name, s_.center, s_.radius) for s_ in cell.large]
        if cell.small is not None:
            cands.append(("small", np.asarray(cell.small.center), cell.small.radius))
        err = [abs(np.linalg.norm(pt - c) - r) / r for _, c, r in cands]
        k = int(np.argmin(err))
        if err[k] > 1e-6:
            raise RuntimeError(f"sphere surface {s} matches no sphere (best rel. error {err[k]})")
        return cands[k][0]
    # neck cylinders (or spline patches): the owner is the sphere whose neck it is
    centre = 0.5 * (lo + hi)
    best = min(cell.necks, key=lambda n: np.linalg.norm(n.point + n.axis * n.height - centre))
    return best.owner


def _num(v: float) -> str:
    """A number gmsh's mathex parses: fixed point, no exponent, no double sign."""
    return f"{v:.12f}".rstrip("0").rstrip(".") or "0"


def _dist_expr(c, r) -> str:
    terms = "+".join(
        f"({q}{'-' if v >= 0 else '+'}{_num(abs(v))})^2" for q, v in zip("xyz", c, strict=True)
    )
    return f"(Sqrt({terms})-{_num(r)})"


def set_size_field(model, cell: UnitCell, mp: MeshParams) -> int:
    """Install the background size field; returns the field tag.

    Size = min over: ``h_large + growth·dist`` to every large sphere, ``h_small + growth·dist``
    to the small sphere, ``max(h_min, (dist_A + dist_B) / gap_n)`` for every pair of nearby
    surfaces A, B (spheres and their mirror/periodic images: the local gap width), and
    ``h_bulk``. All distances are analytic, so the field is exact and cheap. The terms form
    one MathEval field, a balanced tree of ``Min``: the same values as a ``Min`` field over
    one MathEval field per term (the same meshes, node for node), ~20 % less meshing time
    (gmsh's per-field overhead dominated the ~50 evaluations per size query).
    """
    mp = mp.for_packing(cell.packing)
    L, s = cell.L, mp.scale
    h_bulk, h_large = mp.h_bulk * L * s, mp.h_large * L * s
    h_small = min(cell.small.diameter / mp.small_n * s, h_large) if cell.small else h_large
    h_min = min(mp.h_min * L * s, h_small)
    # the growth term is a size too: scaled with the rest, refined levels are geometrically
    # similar (with it unscaled, the graded zones around the spheres barely refined)
    g = mp.growth * s
    fl = model.mesh.field
    terms = []
    add = terms.append

    add(_num(h_bulk))
    R = cell.large[0].radius
    lattice = [(n, c) for n, c in cell._lattice(R)]
    near = [
        (n, c)
        for n, c in lattice
        if np.all(c > -R - h_bulk) and np.all(c < L + R + h_bulk)  # touches the cell
    ]
    for _, c in near:
        if np.all(c >= -R) and np.all(c <= L + R):
            add(f"{_num(h_large)}+{_num(g)}*{_dist_expr(c, R)}")
    bodies = [(c, R) for _, c in near]
    if cell.small is not None:
        cs, rs = np.asarray(cell.small.center), cell.small.radius
        add(f"{_num(h_small)}+{_num(g)}*{_dist_expr(cs, rs)}")
        bodies_small = [(cs, rs)]
        for axis, frac in FACES.values():  # mirror images of the small sphere near a face
            m = cs.copy()
            m[axis] = 2 * frac * L - m[axis]
            bodies_small.append((m, rs))
    else:
        bodies_small = []
    pairs = []
    for (ca, ra), (cb, rb) in combinations(bodies, 2):
        gap = np.linalg.norm(ca - cb) - ra - rb
        if gap < mp.gap_n * h_large and _pair_near_cell(ca, cb, L):
            pairs.append((ca, ra, cb, rb, mp.gap_n))
    for ca, ra in bodies_small[:1]:
        for cb, rb in bodies + bodies_small[1:]:
            gap = np.linalg.norm(ca - cb) - ra - rb
            if gap < mp.gap_n_small * h_large:
                pairs.append((ca, ra, cb, rb, mp.gap_n_small))
    for ca, ra, cb, rb, n in pairs:
        add(f"Max({_num(h_min)},({_dist_expr(ca, ra)}+{_dist_expr(cb, rb)})*{_num(s / n)})")

    def tree(es):
        if len(es) == 1:
            return es[0]
        m = len(es) // 2
        return f"Min({tree(es[:m])},{tree(es[m:])})"

    f = fl.add("MathEval")
    fl.setString(f, "F", tree(terms))
    fl.setAsBackgroundMesh(f)
    log.debug("size field: %d terms, %d gap pairs", len(terms), len(pairs))
    return f


def _pair_near_cell(ca, cb, L) -> bool:
    mid = 0.5 * (ca + cb)
    return bool(np.all(mid >= -1e-9 * L) and np.all(mid <= L * (1 + 1e-9)))


def generate_mesh(model, cell: UnitCell, mp: MeshParams | None = None) -> MeshStats:
    """Mesh the built model: size field, 3-D mesh, optional order 2; returns statistics."""
    import gmsh

    mp = mp or RESOLUTIONS["production"]
    t0 = time.perf_counter()
    for k, v in (
        ("General.NumThreads", mp.threads),
        ("Mesh.MeshSizeExtendFromBoundary", 0),
        ("Mesh.MeshSizeFromPoints", 0),
        ("Mesh.MeshSizeFromCurvature", 0),
        ("Mesh.Algorithm", mp.algorithm2d),
        ("Mesh.LcIntegrationPrecision", mp.lc_integration_precision),
        ("Mesh.Algorithm3D", mp.algorithm3d),
        ("Mesh.Optimize", 1),
        ("Mesh.HighOrderOptimize", 0),
    ):
        gmsh.option.setNumber(k, v)
    set_size_field(model, cell, mp)
    try:
        model.mesh.generate(3)
    except Exception as err:  # noqa: BLE001 - gmsh raises bare Exception
        if mp.algorithm3d == 1:
            raise
        log.warning("3-D algorithm %d failed (%s); retrying with Delaunay", mp.algorithm3d, err)
        model.mesh.clear()
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        model.mesh.generate(3)
    if mp.order == 2:
        model.mesh.setOrder(2)
        bad = _inverted(model)
        n_fixed = _n_inverted(bad)
        if n_fixed:
            # Curving straight tetrahedra onto the spheres inverts a few thin ones near the
            # neck rims; an inverted cell breaks the discrete divergence theorem (a uniform
            # pressure then drives a spurious flow). Straightening their edges is cheap and
            # local (an O(h²) geometry error on a handful of boundary edges); gmsh's elastic
            # untangling costs ~20 s on a production SC mesh and aborts gmsh 4.13.
            log.info("%d inverted curved cells: straightening them", n_fixed)
            for _ in range(3):  # a straightened edge may rarely invert a neighbour
                _straighten_inverted(model, bad)
                bad = _inverted(model)
                if not _n_inverted(bad):
                    break
            n_bad = _n_inverted(bad)
            if n_bad:
                raise RuntimeError(f"{n_bad} curved cells remain inverted after optimisation")
    else:
        n_fixed = 0
    wall = time.perf_counter() - t0
    return _mesh_stats(model, cell, mp.order, wall, n_fixed)


def _inverted(model) -> dict[int, np.ndarray]:
    """Per order-2 element type, the element positions whose Jacobian determinant is ≤ 0.

    Sampled at a dense Gauss rule and the vertices (det J is a degree-3 polynomial).
    """
    etypes, _, _ = model.mesh.getElements(3)
    out = {}
    for et in etypes:
        if et != 11:
            continue
        pts, _ = model.mesh.getIntegrationPoints(et, "Gauss6")
        pts = np.concatenate([np.asarray(pts), [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]])
        dets = _tet_dets(model, et, pts)
        out[et] = np.flatnonzero(dets.min(axis=1) <= 0)
    return out


def _tet10_gradients(pts: np.ndarray) -> np.ndarray:
    """(P, 10, 3) reference gradients of gmsh's 10-node tetrahedron at the points (P, 3)."""
    lam = np.column_stack([1.0 - pts.sum(axis=1), pts])  # barycentric coordinates
    dlam = np.array([[-1.0, -1.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    g = np.empty((len(pts), 10, 3))
    for i in range(4):  # vertices: λ(2λ − 1)
        g[:, i] = (4.0 * lam[:, i] - 1.0)[:, None] * dlam[i]
    for k, (a, b) in enumerate(_TET10_EDGES):  # edge nodes: 4 λ_a λ_b
        g[:, 4 + k] = 4.0 * (lam[:, a, None] * dlam[b] + lam[:, b, None] * dlam[a])
    return g


def _det3(J: np.ndarray) -> np.ndarray:
    return (
        J[..., 0, 0] * (J[..., 1, 1] * J[..., 2, 2] - J[..., 1, 2] * J[..., 2, 1])
        - J[..., 0, 1] * (J[..., 1, 0] * J[..., 2, 2] - J[..., 1, 2] * J[..., 2, 0])
        + J[..., 0, 2] * (J[..., 1, 0] * J[..., 2, 1] - J[..., 1, 1] * J[..., 2, 0])
    )


def _tet_dets(model, et: int, pts) -> np.ndarray:
    """Jacobian determinants (E, P) of the type-``et`` tetrahedra (4 or 11) at points ``pts``.

    The same values as gmsh's ``getJacobians`` (to ~1e-12 relative) at a fraction of its cost
    (it also returns the Jacobians and the points, ~10⁷ numbers on a production mesh): straight
    elements get their constant det from the vertices, curved ones the P2 map's gradients.
    """
    etypes, _, enodes = model.mesh.getElements(3)
    nodes = enodes[list(etypes).index(et)]
    npe = 4 if et == 4 else 10
    ntags, coords, _ = model.mesh.getNodes()
    xyz = np.zeros((int(ntags.max()) + 1, 3))
    xyz[ntags.astype(int)] = coords.reshape(-1, 3)
    X = xyz[np.asarray(nodes).reshape(-1, npe).astype(int)]  # (E, npe, 3)
    P = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    e1, e2, e3 = (X[:, k] - X[:, 0] for k in (1, 2, 3))
    out = np.repeat(np.einsum("ij,ij->i", e1, np.cross(e2, e3))[:, None], len(P), axis=1)
    if npe == 10:
        a, b = np.array(_TET10_EDGES).T
        off = np.abs(X[:, 4:] - 0.5 * (X[:, a] + X[:, b])).max(axis=(1, 2))
        curved = np.flatnonzero(off > 0.0)
        g = _tet10_gradients(P)
        for s in range(0, len(curved), 4096):  # (chunk, P, 3, 3) Jacobians at a time
            c = curved[s : s + 4096]
            out[c] = _det3(np.swapaxes(X[c], 1, 2)[:, None] @ g[None])
    return out


def _n_inverted(bad: dict[int, np.ndarray]) -> int:
    """Number of inverted elements in an :func:`_inverted` result."""
    return sum(len(b) for b in bad.values())


_TET10_EDGES = ((0, 1), (1, 2), (2, 0), (3, 0), (3, 2), (3, 1))  # gmsh order of nodes 4..9


def _straighten_inverted(model, bad: dict[int, np.ndarray] | None = None) -> int:
    """Move the edge nodes of inverted order-2 tetrahedra to the edge midpoints.

    ``bad`` is :func:`_inverted` of the current mesh (computed if not given).
    """
    bad = _inverted(model) if bad is None else bad
    etypes, etags, enodes = model.mesh.getElements(3)
    n = 0
    for et, tags, nodes in zip(etypes, etags, enodes, strict=True):
        if et != 11:
            continue
        conn = np.asarray(nodes).reshape(len(tags), 10)
        for e in bad.get(et, ()):
            for k, (a, b) in enumerate(_TET10_EDGES):
                xa = model.mesh.getNode(int(conn[e, a]))[0]
                xb = model.mesh.getNode(int(conn[e, b]))[0]
                model.mesh.setNode(int(conn[e, 4 + k]), list(0.5 * (xa + xb)), [])
            n += 1
    log.info("straightened %d inverted curved cells", n)
    return n


def _mesh_stats(model, cell, order, wall, n_straightened=0) -> MeshStats:
    etypes, etags, enodes = model.mesh.getElements(3)
    tets = [(t, tg, nd) for t, tg, nd in zip(etypes, etags, enodes, strict=True) if t in (4, 11)]
    if not tets:
        raise RuntimeError("gmsh produced no tetrahedra")
    et, tags, nodes = tets[0]
    n_cells = len(tags)
    npe = 4 if et == 4 else 10
    nodes = np.asarray(nodes).reshape(n_cells, npe)[:, :4]
    ntags, coords, _ = model.mesh.getNodes()
    xyz = np.zeros((int(ntags.max()) + 1, 3))
    xyz[ntags.astype(int)] = coords.reshape(-1, 3)
    v = xyz[nodes.astype(int)]
    edges = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    lens = np.stack([np.linalg.norm(v[:, a] - v[:, b], axis=1) for a, b in edges], axis=1)
    # shape quality 6√2·V/ℓ_rms³ of the straight tetrahedra: 1 for a regular one, 0 degenerate
    e1, e2, e3 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], v[:, 3] - v[:, 0]
    vol_lin = np.abs(np.einsum("ij,ij->i", e1, np.cross(e2, e3))) / 6
    q = 6 * np.sqrt(2) * vol_lin / np.sqrt(np.mean(lens**2, axis=1)) ** 3
    # curved volume from the Jacobian determinants at a degree-2 rule (exact for P2 maps' det
    # up to degree 3 within 1e-6 here)
    vol = 0.0
    try:
        pts, w = model.mesh.getIntegrationPoints(et, "Gauss4")
        vol = float(np.sum(_tet_dets(model, et, pts) @ np.asarray(w)))
    except Exception:  # noqa: BLE001
        vol = float("nan")
    vols = model.getEntities(3)
    geo = float(sum(model.occ.getMass(3, t) for _, t in vols))
    return MeshStats(
        n_nodes=len(ntags),
        n_cells=n_cells,
        order=order,
        h_min=float(lens.min()),
        h_max=float(lens.max()),
        quality_min=float(q.min()),
        quality_mean=float(q.mean()),
        fluid_volume=vol,
        geometric_volume=geo,
        wall_time_s=wall,
        n_straightened=n_straightened,
    )


class gmsh_session:
    """Context manager: initialise gmsh quietly (single-threaded) and finalise it after."""

    def __init__(self, verbosity: int = 0):
        self.verbosity = verbosity

    def __enter__(self):
        import gmsh

        self._owns = not gmsh.isInitialized() if hasattr(gmsh, "isInitialized") else True
        if self._owns:
            if _accepts_read_config():
                gmsh.initialize(readConfigFiles=False)
            else:
                gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 1 if self.verbosity else 0)
        gmsh.option.setNumber("General.Verbosity", self.verbosity)
        gmsh.model.add("dragnet_cell")
        return gmsh

    def __exit__(self, *exc):
        import gmsh

        if self._owns:
            gmsh.finalize()
        else:
            gmsh.model.remove()
        return False


def _accepts_read_config() -> bool:
    import inspect

    import gmsh

    try:
        return "readConfigFiles" in inspect.signature(gmsh.initialize).parameters
    except (TypeError, ValueError):
        return False
