r"""Fluid forces on DEM spheres: drag laws, buoyancy, and :class:`FluidForces` that combines them.

Drag laws (``law=`` of :class:`FluidForces` and of :class:`dragnet.dem_hook.yade.DragCoupling`):

``"stokes"``
    Isolated sphere in a viscous fluid, :math:`\mathbf F = 3\pi\mu d(\mathbf u_f - \mathbf v)`
    (eq. 3.1 of the thesis), with the flow provider's water velocity :math:`\mathbf u_f`.
``"cgm_v"``
    Coarse-grid drag shared by volume (eqs. 3.11, 4.4, 5.9):
    :math:`\mathbf F_i = -(\nabla P - \rho_w\mathbf g) V_i / (1 - n)`, n the porosity of the
    cell holding the particle's centre. Porosity counts each piece of a sphere in its own
    cell, but the drag gives a sphere that straddles a cell boundary the gradient and porosity
    of its centre's cell: the drags of a cell add up to eq. 4.3's
    :math:`-(\nabla P - \rho_w\mathbf g) V_{cell}` exactly only when no sphere straddles.
``"cgm_s"``
    Shared by surface (eq. 5.12):
    :math:`\mathbf F_i = -(\nabla P - \rho_w\mathbf g) A_i / (\rho_s (1 - n) S_s)`.
``"network"``
    :func:`dragnet.dem_hook.predict_drag` (the trained network for small spheres, CGM-S for the
    large ones) with every sphere of the flow domain and the local driving gradient.
a callable
    ``law(ctx) -> (n, 3)`` forces on the ``ctx.dynamic`` spheres, ``ctx`` a :class:`ForceContext`.

Buoyancy (eq. 3.2) is :math:`-\rho_w V \mathbf g`; gravity itself is the DEM integrator's job.
``force_scale`` multiplies every fluid force: with density scaling (the study's Section 3.5.3,
densities × s to allow a longer DEM step), use ``force_scale = s``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dragnet.cgm import MU_WATER, RHO_W, G, cgm_s_drag, cgm_v_drag

from ._flow import LocalFlow, UniformFlow

__all__ = [
    "LAWS",
    "FluidForces",
    "ForceContext",
    "buoyancy_force",
    "cell_cgm_s_drag",
    "cell_cgm_v_drag",
    "stokes_drag",
]

#: Names of the built-in drag laws.
LAWS = ("stokes", "cgm_v", "cgm_s", "network")


def _volume(r):
    return 4.0 / 3.0 * np.pi * np.asarray(r, dtype=float) ** 3


def stokes_drag(radii, velocities, fluid_velocity=0.0, mu: float = MU_WATER) -> np.ndarray:
    """Stokes drag on isolated spheres, ``3πμd(u_f − v)`` [N] (eq. 3.1).

    Parameters
    ----------
    radii : array_like, (N,)
        Radii [m].
    velocities : array_like, (N, 3)
        Sphere velocities [m/s].
    fluid_velocity : array_like, (3,) or (N, 3)
        Undisturbed water velocity [m/s].
    mu : float
        Dynamic viscosity [Pa·s].
    """
    d = 2.0 * np.asarray(radii, dtype=float)
    rel = np.asarray(fluid_velocity, dtype=float) - np.asarray(velocities, dtype=float)
    return 3.0 * np.pi * mu * d[:, None] * rel


def buoyancy_force(radii, gravity=(0.0, 0.0, -G), rho_w: float = RHO_W) -> np.ndarray:
    """Buoyancy ``−ρ_w V g`` on fully submerged spheres [N], (N, 3) (eq. 3.2)."""
    return -rho_w * _volume(radii)[:, None] * np.asarray(gravity, dtype=float)[None, :]


def cell_cgm_v_drag(radii, flow: LocalFlow) -> np.ndarray:
    """CGM-V drag with the porosity and driving gradient of each particle's cell [N]."""
    return cgm_v_drag(flow.driving_gradient, _volume(radii), _finite(flow.porosity, "porosity"))


def cell_cgm_s_drag(radii, flow: LocalFlow) -> np.ndarray:
    """CGM-S drag with the porosity, specific surface and gradient of each particle's cell [N]."""
    r = np.asarray(radii, dtype=float)
    ss = _finite(flow.specific_surface, "specific_surface")
    return cgm_s_drag(
        flow.driving_gradient,
        4.0 * np.pi * r * r,
        _finite(flow.porosity, "porosity"),
        ss,
        flow.rho_s,
    )


def _finite(x, name):
    x = np.asarray(x, dtype=float)
    bad = ~np.isfinite(x)
    if np.any(bad):
        rows = np.flatnonzero(bad.reshape(len(x), -1).any(axis=1)) if x.ndim else [0]
        raise ValueError(
            f"the flow provider gives no finite {name} for {len(rows)} particle(s) "
            f"(first: row {int(rows[0])} of the dynamic spheres)"
        )
    return x


@dataclass
class ForceContext:
    """What a drag law sees at one update.

    Attributes
    ----------
    positions : ndarray, (N, 3)
        Centres of every sphere of the flow domain [m].
    radii : ndarray, (N,)
        Their radii [m].
    dynamic : ndarray of int, (n,)
        Rows of ``positions`` that receive forces (the free spheres, e.g. the fines).
    velocities : ndarray, (n, 3) or None
        Velocities of the dynamic spheres, if the law asked for them [m/s].
    flow : object
        The flow provider (``local(positions) -> LocalFlow``), already updated.
    """

    positions: np.ndarray
    radii: np.ndarray
    dynamic: np.ndarray
    velocities: np.ndarray | None
    flow: object
    _local: LocalFlow | None = field(default=None, repr=False)

    def local(self) -> LocalFlow:
        """Fluid fields at the dynamic spheres (computed once)."""
        if self._local is None:
            self._local = self.flow.local(self.positions[self.dynamic])
        return self._local


class FluidForces:
    """Fluid force on DEM spheres: drag by the chosen law plus buoyancy, engine-agnostic.

    Parameters
    ----------
    law : {"network", "cgm_v", "cgm_s", "stokes"} or callable
        Drag law (see the module docstring).
    flow : provider, optional
        ``local(positions) -> LocalFlow`` and optionally ``update(positions, radii)``, e.g.
        :class:`~dragnet.coupling.SeepageColumn`; default still water (:class:`UniformFlow`).
    gravity : array_like, (3,)
        Gravity vector [m/s²] (for buoyancy).
    buoyancy : bool
        Add ``−ρ_w V g``.
    rho_w, mu : float
        Water density [kg/m³] and viscosity [Pa·s].
    force_scale : float
        Factor on every fluid force (density scaling).
    model : object, optional
        Network for ``law="network"`` (``predict_drag``'s ``model``; its default if None).
    predict_kwargs : dict, optional
        Further keyword arguments of ``predict_drag`` (``small_threshold``, ``box_size``,
        ``out_of_range``); ``targets`` is set to the dynamic spheres.
    images : callable, optional
        ``images(positions, radii) -> (positions, radii, source)`` of neighbour-only spheres
        added for ``"network"`` (e.g. :class:`~dragnet.coupling.MirrorImages` for walls,
        :class:`~dragnet.coupling.PeriodicImages`), so that the boxes of ``predict_drag`` near
        a lateral boundary see the continued skeleton.
    """

    def __init__(
        self,
        law: str | Callable = "network",
        *,
        flow=None,
        gravity=(0.0, 0.0, -G),
        buoyancy: bool = True,
        rho_w: float = RHO_W,
        mu: float = MU_WATER,
        force_scale: float = 1.0,
        model=None,
        predict_kwargs: dict | None = None,
        images: Callable | None = None,
    ):
        if not callable(law) and law not in LAWS:
            raise ValueError(f"unknown drag law {law!r}: one of {LAWS} or a callable")
        self.law = law
        self.flow = UniformFlow() if flow is None else flow
        self.gravity = np.asarray(gravity, dtype=float)
        if self.gravity.shape != (3,):
            raise ValueError(f"FluidForces: gravity must be 3 numbers in m/s², got {gravity!r}")
        self.buoyancy = bool(buoyancy)
        self.rho_w, self.mu = float(rho_w), float(mu)
        self.force_scale = float(force_scale)
        for name, ok, rule in (
            ("rho_w", self.rho_w > 0, "> 0 kg/m³"),
            ("mu", self.mu > 0, "> 0 Pa·s"),
            ("force_scale", self.force_scale > 0, "> 0"),
        ):
            value = getattr(self, name)
            if not (ok and np.isfinite(value)):
                raise ValueError(f"FluidForces: {name} = {value!r} must be {rule}")
        if not np.all(np.isfinite(self.gravity)):
            raise ValueError(f"FluidForces: gravity = {self.gravity.tolist()} must be finite")
        self.model = model
        self.predict_kwargs = dict(predict_kwargs or {})
        self.images = images
        self._predict = None
        if law == "network":
            try:
                from dragnet.dem_hook import predict_drag
            except ImportError as err:
                raise ImportError(
                    "law='network' needs dragnet.dem_hook.predict_drag, which this dragnet does "
                    f"not have yet ({err}); use law='cgm_s' or 'cgm_v'"
                ) from err
            self._predict = predict_drag

    @property
    def needs_velocity(self) -> bool:
        """Whether the law uses the particle velocities (only ``"stokes"`` of the built-ins)."""
        return self.law == "stokes" or bool(getattr(self.law, "needs_velocity", False))

    def __call__(self, positions, radii, dynamic, velocities=None) -> np.ndarray:
        """Forces [N] on the ``dynamic`` spheres, (n, 3).

        Parameters
        ----------
        positions : array_like, (N, 3)
            Every sphere of the flow domain (fixed skeleton included) [m].
        radii : array_like, (N,)
            Radii [m].
        dynamic : array_like of int, (n,)
            Rows that receive forces.
        velocities : array_like, (n, 3), optional
            Velocities of those spheres (needed by ``"stokes"``).
        """
        pos = np.asarray(positions, dtype=float)
        rad = np.asarray(radii, dtype=float)
        dyn = np.asarray(dynamic, dtype=int)
        if hasattr(self.flow, "update"):
            self.flow.update(pos, rad)
        ctx = ForceContext(pos, rad, dyn, velocities, self.flow)
        rd = rad[dyn]
        law = self.law
        if law == "stokes":
            if velocities is None:
                raise ValueError("the Stokes law needs the particle velocities")
            f = stokes_drag(rd, velocities, ctx.local().fluid_velocity, self.mu)
        elif law == "cgm_v":
            f = cell_cgm_v_drag(rd, ctx.local())
        elif law == "cgm_s":
            f = cell_cgm_s_drag(rd, ctx.local())
        elif law == "network":
            p_all, r_all = pos, rad
            if self.images is not None:
                p_img, r_img, _ = self.images(pos, rad)
                p_all, r_all = np.vstack([pos, p_img]), np.concatenate([rad, r_img])
            grad = self.flow.local(p_all).driving_gradient
            kw = {**self.predict_kwargs, "targets": dyn, "model": self.model}
            f = np.asarray(self._predict(p_all, r_all, grad, **kw), dtype=float)[dyn]
        else:
            f = np.asarray(law(ctx), dtype=float)
        if f.shape != (len(dyn), 3):
            raise ValueError(f"drag law returned shape {f.shape}, expected {(len(dyn), 3)}")
        bad = ~np.isfinite(f).all(axis=1)
        if bad.any():
            # never hand YADE a NaN force: say which body and where
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"drag law {law if isinstance(law, str) else 'callable'!r} gave a non-finite "
                f"force for {int(bad.sum())} sphere(s); first: row {int(dyn[i])} at "
                f"{pos[dyn[i]].tolist()} m, force {f[i].tolist()} N (check the heads and "
                "gradients of the flow provider)"
            )
        if self.buoyancy:
            f = f + buoyancy_force(rd, self.gravity, self.rho_w)
        return self.force_scale * f if self.force_scale != 1.0 else f
