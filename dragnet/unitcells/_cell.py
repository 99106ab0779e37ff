"""Unit-cell geometry: packings, the small sphere, placement rules and analytic measures.

Everything here is pure numpy; gmsh is only needed to mesh a cell (:mod:`._gmsh`).

Conventions (SPEC §1): cube ``[0, L]^3``, mean flow along +y, inlet ``y = 0``, outlet ``y = L``,
lateral faces ``x = 0, L`` and ``z = 0, L``. All lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from itertools import product

import numpy as np

__all__ = [
    "PACKINGS",
    "CONTACT_TREATMENTS",
    "FACES",
    "LargeSphere",
    "Neck",
    "SmallSphere",
    "CellParams",
    "UnitCell",
    "PlacementError",
    "touching_radius",
    "skeleton_porosity",
]

PACKINGS = ("SC", "BCC", "FCC")
CONTACT_TREATMENTS = ("neck", "shrink", "none")
#: Face name -> (axis, coordinate as a fraction of L). Inlet/outlet are normal to y.
FACES = {
    "x0": (0, 0.0),
    "x1": (0, 1.0),
    "inlet": (1, 0.0),
    "outlet": (1, 1.0),
    "z0": (2, 0.0),
    "z1": (2, 1.0),
}
_TOL = 1e-12


class PlacementError(ValueError):
    """A small sphere overlaps, or is closer than the clearance to, a neighbour."""


def touching_radius(packing: str, L: float = 0.01) -> float:
    """Radius [m] at which the large spheres of ``packing`` touch (SPEC §1)."""
    packing = _check_packing(packing)
    return {"SC": L / 4, "BCC": math.sqrt(3) * L / 4, "FCC": L / math.sqrt(8)}[packing]


def skeleton_porosity(packing: str) -> float:
    """Porosity of the touching skeleton: 1 − π/6, 1 − √3π/8, 1 − π/(3√2)."""
    packing = _check_packing(packing)
    return {
        "SC": 1 - math.pi / 6,
        "BCC": 1 - math.sqrt(3) * math.pi / 8,
        "FCC": 1 - math.pi / (3 * math.sqrt(2)),
    }[packing]


def _check_packing(packing: str) -> str:
    p = str(packing).upper()
    if p == "CCP":  # the study's name for FCC
        p = "FCC"
    if p not in PACKINGS:
        raise ValueError(f"packing={packing!r} is not one of {PACKINGS} (or 'CCP' for FCC)")
    return p


def _readonly(a) -> np.ndarray:
    """A read-only float copy (the cell's cached measures rest on its geometry)."""
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _positive_finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name}={value!r} must be a finite number > 0")
    return v


def _lattice_centres(packing: str, L: float) -> list[tuple[str, np.ndarray]]:
    """Names and centres of the large spheres that intersect the cell."""
    out: list[tuple[str, np.ndarray]] = []
    if packing == "SC":
        for i, j, k in product((0, 1), repeat=3):
            out.append((f"sc_{i}{j}{k}", np.array([(1 + 2 * i), (1 + 2 * j), (1 + 2 * k)]) * L / 4))
    else:
        for i, j, k in product((0, 1), repeat=3):
            out.append((f"corner_{i}{j}{k}", np.array([i, j, k], dtype=float) * L))
        if packing == "BCC":
            out.append(("body", np.array([0.5, 0.5, 0.5]) * L))
        else:
            for axis, side in product(range(3), (0, 1)):
                c = np.full(3, 0.5 * L)
                c[axis] = side * L
                out.append((f"face_{'xyz'[axis]}{side}", c))
    return out


@dataclass(frozen=True)
class SmallSphere:
    """The small (mobile) sphere of a cell.

    Attributes
    ----------
    diameter : float
        Diameter d [m].
    center : tuple of float
        Centre (x, y, z) [m], inside the cell.
    """

    diameter: float
    center: tuple[float, float, float]

    def __post_init__(self):
        d = _positive_finite("diameter", self.diameter)
        c = tuple(float(v) for v in np.asarray(self.center, dtype=float).ravel())
        if len(c) != 3:
            raise ValueError(f"center={self.center!r} must have 3 coordinates (x, y, z) in m")
        for name, v in zip("xyz", c, strict=True):
            if not math.isfinite(v):
                raise ValueError(f"center {name}={v!r} is not finite")
        object.__setattr__(self, "diameter", d)
        object.__setattr__(self, "center", c)

    @property
    def radius(self) -> float:
        """Radius [m]."""
        return 0.5 * self.diameter


@dataclass(frozen=True)
class CellParams:
    """Parameters of a unit cell.

    Attributes
    ----------
    packing : {"SC", "BCC", "FCC"}
        Skeleton packing ("CCP" is accepted for FCC).
    L : float
        Cell side [m].
    small : SmallSphere or None
        The small sphere; ``None`` gives a skeleton-only cell.
    skeleton_radius : float or None
        Large-sphere radius [m]. ``None``: touching spheres (SPEC §1). A smaller radius gives a
        skeleton without contacts (used to validate against periodic-array drag).
    contact : {"neck", "shrink", "none"}
        Treatment of the point contacts of a touching skeleton, which no mesher accepts:
        ``"neck"`` fuses each contact with a cylindrical neck of radius ``contact_size * R``
        (the spheres keep their radius; the neck fills only near-stagnant fluid, default
        0.15);
        ``"shrink"`` scales the large spheres by ``1 - contact_size``. Ignored (no contacts)
        when ``skeleton_radius`` is smaller than the touching radius.
    contact_size : float
        Neck radius / R (``"neck"``) or relative radius reduction (``"shrink"``).
    clearance : float
        Smallest allowed gap [m] between the small sphere and a large sphere (or a neck).
        A gap ≤ clearance is rejected, so 0 still rejects touching.
    face_clearance : float or None
        Smallest allowed gap [m] between the small sphere and a cell face. A face is a mirror
        plane in ``"cell"`` mode (the small sphere faces its image across it at twice the
        gap), so the default ``None`` takes ``clearance / 2``: the same smallest gap to the
        image as to a large sphere.
    """

    packing: str
    L: float = 0.01
    small: SmallSphere | None = None
    skeleton_radius: float | None = None
    contact: str = "neck"
    contact_size: float = 0.15
    clearance: float = 0.0
    face_clearance: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "packing", _check_packing(self.packing))
        object.__setattr__(self, "L", _positive_finite("L", self.L))
        if self.skeleton_radius is not None:
            r = _positive_finite("skeleton_radius", self.skeleton_radius)
            rt = touching_radius(self.packing, self.L)
            if r > rt * (1 + 1e-12):
                raise ValueError(
                    f"skeleton_radius={r!r} m exceeds the touching radius {rt:.6g} m of "
                    f"{self.packing} with L={self.L}; allowed range (0, {rt:.6g}]"
                )
            object.__setattr__(self, "skeleton_radius", r)
        if self.contact not in CONTACT_TREATMENTS:
            raise ValueError(f"contact={self.contact!r} is not one of {CONTACT_TREATMENTS}")
        cs = float(self.contact_size)
        hi = 0.5 if self.contact == "neck" else 0.2
        if self.contact != "none" and not (0 < cs <= hi):
            raise ValueError(f"contact_size={self.contact_size!r} out of range (0, {hi}]")
        object.__setattr__(self, "contact_size", cs)
        for name in ("clearance", "face_clearance"):
            raw = getattr(self, name)
            if raw is None and name == "face_clearance":
                continue  # clearance / 2, resolved by face_gap_min (replace() keeps the rule)
            try:
                v = float(raw)
            except (TypeError, ValueError):
                raise ValueError(f"{name}={raw!r} must be a finite number >= 0") from None
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{name}={raw!r} must be a finite number >= 0")
            object.__setattr__(self, name, v)
        if self.small is not None and not isinstance(self.small, SmallSphere):
            raise ValueError(f"small={self.small!r} must be a SmallSphere or None")

    @property
    def face_gap_min(self) -> float:
        """Smallest allowed gap to a cell face [m]: ``face_clearance``, or ``clearance / 2``."""
        return 0.5 * self.clearance if self.face_clearance is None else self.face_clearance


@dataclass(frozen=True)
class LargeSphere:
    """A large sphere of the skeleton as meshed.

    Attributes
    ----------
    name : str
        Physical-group name.
    center : ndarray
        Centre [m].
    radius : float
        Meshed radius [m].
    fraction : float
        Fraction of the sphere inside the cell (1, 1/2, 1/8...).
    """

    name: str
    center: np.ndarray
    radius: float
    fraction: float

    def __post_init__(self):
        object.__setattr__(self, "center", _readonly(self.center))


@dataclass(frozen=True)
class Neck:
    """Half of a contact neck, belonging to one sphere.

    A cylinder of radius ``radius`` from the contact point ``point`` along ``axis`` (unit vector
    toward the owner's centre) up to the sphere surface, fused with the owner.
    """

    owner: str
    point: np.ndarray
    axis: np.ndarray
    radius: float
    height: float  # axial length from the contact plane to the sphere surface at the neck rim
    fraction: float  # fraction inside the cell

    def __post_init__(self):
        object.__setattr__(self, "point", _readonly(self.point))
        object.__setattr__(self, "axis", _readonly(self.axis))

    @property
    def volume_outside_sphere(self) -> float:
        """Solid volume the half-neck adds outside its sphere [m³]."""
        # cylinder of height h minus the spherical cap of height h inside it
        R = (self.radius**2 + 0.0) / (2 * self.height) + self.height / 2  # sphere radius
        cap = math.pi * self.height**2 * (3 * R - self.height) / 3
        return math.pi * self.radius**2 * self.height - cap

    def area_change(self, R: float) -> float:
        """Surface change of the owner [m²]: cylinder wall added minus spherical cap removed."""
        return 2 * math.pi * self.radius * self.height - 2 * math.pi * R * self.height


@dataclass(frozen=True)
class UnitCell:
    """A validated unit cell with its analytic measures.

    Build with :func:`UnitCell.from_params` or ``UnitCell(CellParams(...))``; an invalid small
    sphere raises :class:`PlacementError` naming the neighbour and the gap.
    """

    params: CellParams
    large: tuple[LargeSphere, ...] = field(init=False, repr=False)
    necks: tuple[Neck, ...] = field(init=False, repr=False)

    def __post_init__(self):
        p = self.params
        R_design = self.design_radius
        R = R_design
        touching = p.skeleton_radius is None or p.skeleton_radius >= touching_radius(
            p.packing, p.L
        ) * (1 - 1e-12)
        if touching and p.contact == "shrink":
            R = R_design * (1 - p.contact_size)
        large = []
        for name, c in _lattice_centres(p.packing, p.L):
            k = sum(1 for a in range(3) if abs(c[a]) < _TOL or abs(c[a] - p.L) < _TOL)
            large.append(LargeSphere(name, c, R, 0.5**k))
        object.__setattr__(self, "large", tuple(large))
        necks: list[Neck] = []
        if touching and p.contact == "neck":
            necks = self._make_necks(R)
        object.__setattr__(self, "necks", tuple(necks))
        if p.small is not None:
            bad = self.placement_violations()
            if bad:
                raise PlacementError(bad[0])

    @classmethod
    def from_params(cls, packing, d=None, center=None, **kw) -> UnitCell:
        """Shorthand: ``UnitCell.from_params("SC", d=1e-3, center=(5e-3,)*3)``."""
        small = None if d is None else SmallSphere(d, center)
        return cls(CellParams(packing, small=small, **kw))

    # --- geometry -------------------------------------------------------------------------
    @property
    def packing(self) -> str:
        """Packing name."""
        return self.params.packing

    @property
    def L(self) -> float:
        """Cell side [m]."""
        return self.params.L

    @property
    def small(self) -> SmallSphere | None:
        """The small sphere (or None)."""
        return self.params.small

    @property
    def design_radius(self) -> float:
        """Large-sphere radius of the designed skeleton [m] (touching unless set)."""
        p = self.params
        return (
            p.skeleton_radius if p.skeleton_radius is not None else touching_radius(p.packing, p.L)
        )

    @property
    def D(self) -> float:
        """Large-sphere diameter used in d/D [m]: twice the design radius."""
        return 2 * self.design_radius

    @property
    def d_over_D(self) -> float:
        """Size ratio d/D (NaN without small sphere)."""
        return self.small.diameter / self.D if self.small else float("nan")

    def _lattice(self, R: float) -> list[tuple[str, np.ndarray]]:
        """Centres of the infinite lattice near the cell, each tagged with its in-cell name.

        A centre inside the cell (or on its boundary) carries the name of its sphere (the
        physical group); only centres outside carry the shift of the sphere they image. The
        order (which decides ties of :meth:`nearest_large`) is that of the first version.
        """
        L = self.L
        centres = _lattice_centres(self.packing, L)

        def key(cc):
            return tuple(np.round(cc / L * 1e6).astype(int))

        own = {}
        for name, c in centres:
            own.setdefault(key(c), name)
        out, seen = [], set()
        for name, c in centres:
            for shift in product((-1, 0, 1), repeat=3):
                cc = c + L * np.array(shift)
                k = key(cc)
                if k in seen:
                    continue
                seen.add(k)
                out.append((own.get(k, f"{name}{shift}"), cc))
        return out

    def _make_necks(self, R: float) -> list[Neck]:
        L = self.L
        rn = self.params.contact_size * R
        h = R - math.sqrt(R * R - rn * rn)
        lattice = self._lattice(R)
        necks = []
        for s in self.large:
            for _, c in lattice:
                dist = np.linalg.norm(c - s.center)
                if abs(dist - 2 * R) > 1e-9 * L:
                    continue
                p = 0.5 * (c + s.center)
                axis = (s.center - p) / np.linalg.norm(s.center - p)
                frac = 1.0
                for a in range(3):
                    for plane in (0.0, L):
                        on_plane = abs(p[a] - plane) < _TOL * L
                        if on_plane and abs(axis[a]) < 1e-12:
                            frac *= 0.5  # the neck axis lies in a face: half of it is inside
                        elif on_plane and (axis[a] > 0) != (plane == 0.0):
                            frac = 0.0  # the half-neck points out of the cell
                    if p[a] < -_TOL * L or p[a] > L * (1 + _TOL):
                        frac = 0.0
                if frac > 0:
                    necks.append(Neck(s.name, p, axis, rn, h, frac))
        return necks

    # --- placement rules ------------------------------------------------------------------
    def gap_table(self, centers, radii) -> dict[str, tuple[list[str], np.ndarray]]:
        """Gaps [m] from small spheres to every neighbour kind, vectorised.

        Parameters
        ----------
        centers : (N, 3) array_like
            Small-sphere centres [m].
        radii : (N,) array_like
            Small-sphere radii [m].

        Returns
        -------
        dict
            ``{"face"|"sphere"|"neck": (names, gaps)}`` with ``gaps`` of shape (N, M). Large
            spheres use the design radius; necks their cylinder envelope.
        """
        c = np.atleast_2d(np.asarray(centers, dtype=float))
        r = np.asarray(radii, dtype=float).reshape(-1, 1)
        L = self.L
        fnames = list(FACES)
        fg = np.stack([np.abs(c[:, a] - f * L) for a, f in FACES.values()], axis=1) - r
        lat = self._lattice(self.design_radius)
        lc = np.array([cc for _, cc in lat])
        sg = np.linalg.norm(c[:, None, :] - lc[None], axis=2) - self.design_radius - r
        out = {"face": (fnames, fg), "sphere": ([n for n, _ in lat], sg)}
        if self.necks:
            ng = np.empty((len(c), len(self.necks)))
            for j, n in enumerate(self.necks):
                v = c - n.point
                t = v @ n.axis
                radial = np.linalg.norm(v - t[:, None] * n.axis, axis=1)
                ng[:, j] = np.hypot(
                    np.maximum(radial - n.radius, 0), np.maximum(np.abs(t) - n.height, 0)
                )
            out["neck"] = (
                [f"neck of {n.owner} at {np.round(n.point, 9).tolist()}" for n in self.necks],
                ng - r,
            )
        return out

    def valid_mask(self, centers, radii) -> np.ndarray:
        """Which small spheres (centres, radii in m) obey every placement rule."""
        c = np.atleast_2d(np.asarray(centers, dtype=float))
        inside = np.all((c > 0) & (c < self.L), axis=1)
        tol = 1e-12 * self.L  # a gap of exactly the clearance (e.g. touching) is rejected
        ok = inside.copy()
        for kind, (_, g) in self.gap_table(c, radii).items():
            lim = self.params.face_gap_min if kind == "face" else self.params.clearance
            ok &= np.all(g > lim + tol, axis=1)
        return ok

    def placement_violations(self) -> list[str]:
        """Every rule the small sphere breaks, as messages naming neighbour and gap (m)."""
        p, s = self.params, self.small
        if s is None:
            return []
        c, L = np.asarray(s.center), self.L
        out = [
            f"small sphere centre {name}={float(v)!r} m is outside the cell, allowed (0, {L})"
            for name, v in zip("xyz", c, strict=True)
            if not (0 < v < L)
        ]
        if out:
            return out
        tol = 1e-12 * L
        for kind, (names, g) in self.gap_table(c, [s.radius]).items():
            lim = p.face_gap_min if kind == "face" else p.clearance
            what = {"face": "face", "sphere": "large sphere", "neck": "contact"}[kind]
            limname = "face_clearance" if kind == "face" else "clearance"
            for name, gap in zip(names, g[0], strict=True):
                if gap <= lim + tol:
                    verb = "overlaps" if gap < -tol else "is too close to"
                    out.append(
                        f"small sphere (d={s.diameter:.6g} m at {list(c)}) {verb} {what} "
                        f"'{name}': gap {gap:.4g} m, must exceed {limname}={lim:.4g} m"
                    )
        return out

    # --- analytic measures ----------------------------------------------------------------
    @cached_property
    def large_volumes(self) -> dict[str, float]:
        """Volume inside the cell of each meshed large sphere incl. its necks [m³]."""
        v = {s.name: s.fraction * 4 / 3 * math.pi * s.radius**3 for s in self.large}
        for n in self.necks:
            v[n.owner] += n.fraction * n.volume_outside_sphere
        return v

    @cached_property
    def large_areas(self) -> dict[str, float]:
        """Fluid-wetted area inside the cell of each meshed large sphere incl. necks [m²]."""
        a = {s.name: s.fraction * 4 * math.pi * s.radius**2 for s in self.large}
        for n in self.necks:
            a[n.owner] += n.fraction * n.area_change(self.large[0].radius)
        return a

    @property
    def small_volume(self) -> float:
        """Volume of the small sphere [m³] (0 without one)."""
        return math.pi / 6 * self.small.diameter**3 if self.small else 0.0

    @property
    def small_area(self) -> float:
        """Surface of the small sphere [m²] (0 without one)."""
        return math.pi * self.small.diameter**2 if self.small else 0.0

    def porosity(self, include_small: bool = True, design: bool = False) -> float:
        """Cell porosity.

        Parameters
        ----------
        include_small : bool
            Count the small sphere as solid.
        design : bool
            Use the designed skeleton (touching spheres, no contact treatment) instead of the
            meshed one.
        """
        if design:
            R = self.design_radius
            vs = sum(s.fraction for s in self.large) * 4 / 3 * math.pi * R**3
        else:
            vs = sum(self.large_volumes.values())
        if include_small:
            vs += self.small_volume
        return 1.0 - vs / self.L**3

    def particle_volumes(self, design: bool = True) -> dict[str, float]:
        """Volume inside the cell of every particle, small sphere last [m³].

        ``design=True`` (default, what a DEM code sees): ideal spheres of the design radius.
        """
        if design:
            R = self.design_radius
            v = {s.name: s.fraction * 4 / 3 * math.pi * R**3 for s in self.large}
        else:
            v = dict(self.large_volumes)
        if self.small:
            v["small"] = self.small_volume
        return v

    def particle_areas(self, design: bool = True) -> dict[str, float]:
        """Surface inside the cell of every particle, small sphere last [m²]."""
        if design:
            R = self.design_radius
            a = {s.name: s.fraction * 4 * math.pi * R**2 for s in self.large}
        else:
            a = dict(self.large_areas)
        if self.small:
            a["small"] = self.small_area
        return a

    def cut_areas(self, face: str, extent=None) -> dict[str, float]:
        """Area of each meshed large sphere's section by an inlet/outlet plane [m²].

        Used for the cut-sphere force correction (SPEC §2); sections of contact necks (normal
        to the face, or lying in it) are included. ``extent`` (the box ``[0, e]`` of a cell
        reduced by its mirror planes, :meth:`mirror_planes`) keeps the parts inside that box:
        a section centred on a box face counts half, one beyond it not at all (no section of
        these cells straddles a box face off its centre: R < L/2, necks end on the planes).
        """
        axis, frac = FACES[face]
        plane = frac * self.L
        ext = np.full(3, self.L) if extent is None else np.asarray(extent, dtype=float)
        tol = _TOL * self.L

        def share(c) -> float:
            f = 1.0
            for a in range(3):
                if a == axis:
                    continue
                if abs(c[a]) < tol or abs(c[a] - ext[a]) < tol:
                    f *= 0.5  # centred on a box face: half of it inside
                elif not (0 < c[a] < ext[a]):
                    return 0.0
            return f

        out = {}
        for s in self.large:
            if abs(s.center[axis] - plane) < tol:
                f = share(s.center)
                if f:
                    out[s.name] = math.pi * s.radius**2 * f
        R = self.large[0].radius
        for n in self.necks:
            if abs(n.point[axis] - plane) >= tol:
                continue
            rn = n.radius
            if abs(abs(n.axis[axis]) - 1) < 1e-12:  # neck normal to the face: a disk
                extra = math.pi * rn**2
            elif abs(n.axis[axis]) < 1e-12:  # neck lying in the face: strip outside the disk
                extra = 2 * rn * R - rn * math.sqrt(R * R - rn * rn) - R * R * math.asin(rn / R)
            else:
                raise NotImplementedError("oblique neck through an inlet/outlet plane")
            f = share(n.point)
            if f:
                out[n.owner] = out.get(n.owner, 0.0) + extra * f
        return out

    def mirror_partner(self, name: str, axis: int) -> str | None:
        """The sphere that mirrors ``name`` in the plane ``x[axis] = L/2``.

        Itself if centred on the plane; None if there is none (no symmetry there).
        """
        if name == "small":
            c = self.small.center if self.small is not None else None
            ok = c is not None and abs(c[axis] - self.L / 2) <= _TOL * self.L
            return "small" if ok else None
        by = {s.name: s for s in self.large}
        s = by[name]
        m = np.array(s.center, dtype=float)
        m[axis] = self.L - m[axis]
        for t in self.large:
            if abs(t.radius - s.radius) <= _TOL * self.L and np.all(
                np.abs(np.asarray(t.center) - m) <= _TOL * self.L
            ):
                return t.name
        return None

    def mirror_planes(self) -> tuple[bool, bool]:
        """Whether the cell is symmetric in the planes x = L/2 and z = L/2.

        The skeleton is (its spheres and necks map onto each other); the small sphere must be
        centred on the plane. A Stokes solve in ``cell`` mode may then use half (or a quarter)
        of the cell with a symmetry condition on the plane (``StokesParams(symmetry=True)``).
        The flow direction y has no such plane: its mid-plane reverses the flow.
        """
        out = []
        for axis in (0, 2):
            ok = self.small is None or self.mirror_partner("small", axis) == "small"
            ok = ok and all(self.mirror_partner(s.name, axis) is not None for s in self.large)
            if ok:  # necks map onto necks: same owner mirror, point and axis mirrored
                for n in self.necks:
                    mp = np.array(n.point, dtype=float)
                    mp[axis] = self.L - mp[axis]
                    ma = np.array(n.axis, dtype=float)
                    ma[axis] = -ma[axis]
                    owner = self.mirror_partner(n.owner, axis)
                    if not any(
                        k.owner == owner
                        and np.all(np.abs(np.asarray(k.point) - mp) <= _TOL * self.L)
                        and np.all(np.abs(np.asarray(k.axis) - ma) <= 1e-9)
                        for k in self.necks
                    ):
                        ok = False
                        break
            out.append(bool(ok))
        return out[0], out[1]

    def nearest_large(self) -> tuple[str, np.ndarray]:
        """Name and signed offset (small − large centre) [m] of the nearest large sphere.

        The search covers the periodic lattice around the cell, so the nearest sphere may be an
        image outside the cell (its name then carries the shift).
        """
        if self.small is None:
            raise ValueError("the cell has no small sphere")
        c = np.asarray(self.small.center)
        best = None
        for name, cc in self._lattice(self.design_radius):
            dist = float(np.linalg.norm(c - cc))
            if best is None or dist < best[0] - 1e-12 * self.L:
                best = (dist, name, c - cc)
        return best[1], best[2]

    def features(self) -> dict[str, float]:
        """The study's scalar descriptors of the small sphere (SPEC §4).

        Returns d/D, porosity (design skeleton incl. small sphere), porosity of the skeleton,
        CGM-V and CGM-S shares, and the offsets dx, dy, dz [m] to the nearest large centre.
        """
        from dragnet.cgm import cgm_s_share, cgm_v_share

        if self.small is None:
            raise ValueError("the cell has no small sphere")
        vols = np.array(list(self.particle_volumes().values()))
        areas = np.array(list(self.particle_areas().values()))
        _, off = self.nearest_large()
        return {
            "d_over_D": self.d_over_D,
            "porosity": self.porosity(include_small=True, design=True),
            "porosity_skeleton": self.porosity(include_small=False, design=True),
            "cgm_v": float(cgm_v_share(vols)[-1]),
            "cgm_s": float(cgm_s_share(areas)[-1]),
            "dx": float(off[0]),
            "dy": float(off[1]),
            "dz": float(off[2]),
        }
