"""YADE adapter: fluid drag and buoyancy on DEM spheres every k steps, as permanent forces.

:class:`DragCoupling` is installed as a YADE ``PyRunner`` (``iterPeriod=k``, ``initRun=True``,
by default first in ``O.engines`` so that the forces it sets act in the same step). Each run:

1. reads the positions of every sphere in bulk, with ``utils.coordsAndDisplacements`` (one C++
   loop per coordinate: about 0.2 µs per sphere, against 6–9 µs for per-body ``b.state.pos``
   converted to numpy; the per-cell CGM laws need only the column axis, so only it is read);
   radii, ids and the ``dynamic`` flags are read once and kept;
2. reads the velocities of the forced spheres only if the law needs them (``"stokes"``);
3. lets a callback remove bodies (e.g. fines that left through the outlet);
4. updates the flow provider (e.g. :class:`dragnet.coupling.SeepageColumn`: binning,
   Kozeny–Carman, dolfinx Darcy) and computes drag + buoyancy with
   :class:`dragnet.coupling.FluidForces` (laws ``"network"`` = ``predict_drag``, ``"cgm_v"``,
   ``"cgm_s"``, ``"stokes"`` or a callable);
5. applies them with ``O.forces.setPermF`` (the container is pre-sized once with the largest
   id, otherwise the first pass is O(N²)); permanent forces persist until the next run.

Gravity stays with ``NewtonIntegrator`` (its ``gravity`` is read for the buoyancy). Beware its
default ``damping=0.2``, which is not a fluid force: set ``damping=0`` unless you want it.

Importing this module does not import yade: :func:`import_yade` does, when a coupling is built.
``import yade`` prints a line on stdout; :func:`import_yade` swallows it.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import logging
import time
from collections.abc import Callable, Iterable

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["DragCoupling", "import_yade", "engine_of"]

_COUNTER = itertools.count()


def import_yade():
    """Import and return the ``yade`` module, without its banner line on stdout."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        import yade
        import yade.utils  # noqa: F401
        import yade.wrapper  # noqa: F401
    return yade


def engine_of(cls_name: str):
    """The first engine of ``O.engines`` whose class is named ``cls_name`` (None if none)."""
    yade = import_yade()
    for e in yade.O.engines:
        if type(e).__name__ == cls_name:
            return e
    return None


class DragCoupling:
    """Fluid forces on YADE spheres every ``every`` steps (see the module docstring).

    Parameters
    ----------
    law : {"network", "cgm_v", "cgm_s", "stokes"}, callable or FluidForces
        Drag law of :class:`dragnet.coupling.FluidForces` (default: ``predict_drag``), or a
        ready :class:`~dragnet.coupling.FluidForces` (then no ``**fluid`` arguments).
    every : int
        Update period k in DEM steps (``PyRunner.iterPeriod``).
    ids : iterable of int, optional
        Bodies that receive forces; default every dynamic sphere. Every sphere (fixed ones
        included) is passed to the flow provider and to the law as the flow domain.
    on_state : callable, optional
        ``on_state(coupling, positions) -> ids to erase or None``, called after each read with
        the positions of :attr:`sphere_ids`; erased bodies are dropped before the forces.
    wrap_periodic : bool
        In a periodic scene, wrap positions into the cell (orthogonal cells) before use.
    read_axes : tuple of int, optional
        Coordinates to read (one bulk call each); the others are NaN. Default: only the column
        axis for the per-cell laws ``"cgm_v"``/``"cgm_s"`` with a flow provider that has an
        ``axis`` (:class:`dragnet.coupling.SeepageColumn`), all three otherwise.
    **fluid
        Parameters of :class:`dragnet.coupling.FluidForces` (``flow``, ``gravity``,
        ``buoyancy``, ``rho_w``, ``mu``, ``force_scale``, ``model``, ``predict_kwargs``,
        ``images``). ``gravity`` defaults to ``NewtonIntegrator.gravity`` (for the buoyancy).

    Attributes
    ----------
    stats : dict
        ``calls``, and the wall-clock seconds of :meth:`update` spent reading the state
        (``read``), in the flow provider and the law (``forces``), in setPermF (``apply``), in
        all (``total``), and its process CPU seconds (``cpu``).
    erased : list of int
        Bodies erased through :meth:`erase` (e.g. by ``on_state``).
    last_positions, last_forces : ndarray
        Positions of :attr:`sphere_ids` and forces on :attr:`dynamic_ids` of the last update.
    """

    def __init__(
        self,
        law="network",
        *,
        every: int = 10,
        ids: Iterable[int] | None = None,
        on_state: Callable | None = None,
        wrap_periodic: bool = False,
        read_axes: tuple[int, ...] | None = None,
        **fluid,
    ):
        from dragnet.coupling import FluidForces

        if int(every) < 1:
            raise ValueError(f"every must be >= 1 (PyRunner iterPeriod=0 never runs), got {every}")
        self.every = int(every)
        self._yade = import_yade()
        if isinstance(law, FluidForces):
            if fluid:
                raise TypeError(
                    f"DragCoupling got a FluidForces and FluidForces arguments {sorted(fluid)}: "
                    "set them on the FluidForces"
                )
            self.forces = law
            newton = engine_of("NewtonIntegrator")
            if (
                newton is not None
                and law.buoyancy
                and not np.allclose(tuple(newton.gravity), law.gravity, rtol=1e-12, atol=0)
            ):
                log.warning(
                    "the FluidForces' buoyancy uses gravity %s, the NewtonIntegrator %s",
                    tuple(law.gravity.tolist()),
                    tuple(newton.gravity),
                )
        else:
            if fluid.get("gravity") is None:
                newton = engine_of("NewtonIntegrator")
                if newton is None:
                    log.warning(
                        "DragCoupling: no NewtonIntegrator in O.engines yet; buoyancy uses "
                        "gravity (0, 0, -9.81) m/s² (pass gravity= to set it)"
                    )
                fluid["gravity"] = tuple(newton.gravity) if newton is not None else (0, 0, -9.81)
            self.forces = FluidForces(law, **fluid)
        law = self.forces.law
        if self.forces.needs_velocity and self.every > 1:
            # the velocity-dependent force is held for `every` steps: explicit and stable only
            # while every * dt < 2 tau (tau = m / (3 pi mu d), the particle relaxation time)
            log.warning(
                "DragCoupling(every=%d) with a velocity-dependent law: the force is held for %d "
                "steps, stable only if %d * O.dt < 2 m / (3 pi mu d) for every particle",
                self.every,
                self.every,
                self.every,
            )
        self._ids_wanted = None if ids is None else set(int(i) for i in ids)
        self.on_state = on_state
        self.wrap_periodic = bool(wrap_periodic)
        if read_axes is None:
            axis = getattr(self.forces.flow, "axis", None)
            per_cell = law in ("cgm_v", "cgm_s") and axis is not None
            read_axes = (int(axis),) if per_cell else (0, 1, 2)
        self.read_axes = tuple(sorted(int(a) for a in read_axes))
        if not self.read_axes or any(a not in (0, 1, 2) for a in self.read_axes):
            raise ValueError(f"read_axes must be a non-empty subset of (0, 1, 2), got {read_axes}")
        self.runner = None
        self.name = f"_dragnet_coupling_{next(_COUNTER)}"
        self.stats = {
            "calls": 0,
            "read": 0.0,
            "forces": 0.0,
            "apply": 0.0,
            "total": 0.0,
            "cpu": 0.0,
        }
        self.erased: list[int] = []
        self.last_positions: np.ndarray | None = None
        self.last_forces: np.ndarray | None = None
        self._permf_size = -1
        self.refresh()

    # -- bodies ---------------------------------------------------------------------------

    def refresh(self) -> None:
        """Re-read the bodies (ids, radii, flags).

        Called by :meth:`read_positions` when the scene's bodies changed: the number of live
        bodies or the container's size, which every ``O.bodies.append`` increases (YADE gives
        a new body the id ``len(O.bodies)``; erasing leaves a hole). Call it yourself after
        ``O.bodies.insertAtId``, which can refill a hole unnoticed.
        """
        y = self._yade
        self._container_len = len(y.O.bodies)
        sphere_cls = y.wrapper.Sphere
        ids, rad, dyn = [], [], []
        for b in y.O.bodies:
            ids.append(b.id)
            if isinstance(b.shape, sphere_cls):
                rad.append(b.shape.radius)
                want = b.dynamic if self._ids_wanted is None else b.id in self._ids_wanted
                dyn.append(bool(want))
            else:
                rad.append(np.nan)
                dyn.append(False)
        self._all_ids = np.asarray(ids, dtype=np.int64)
        self._radius = np.asarray(rad, dtype=float)
        self._is_dyn = np.asarray(dyn, dtype=bool)
        self._derive()
        self._presize()

    def _derive(self) -> None:
        sph = ~np.isnan(self._radius)
        self._sph = np.flatnonzero(sph)
        self._dyn_in_sph = np.flatnonzero(self._is_dyn[self._sph])
        self._dyn_ids = self._all_ids[self._sph][self._dyn_in_sph]
        self._dyn_id_list = self._dyn_ids.tolist()
        if self.forces.needs_velocity:
            bodies = self._yade.O.bodies
            self._dyn_states = [bodies[i].state for i in self._dyn_id_list]

    def _presize(self) -> None:
        if len(self._all_ids) == 0:
            return
        top = int(self._all_ids.max())
        if top > self._permf_size:
            f = self._yade.O.forces
            f.setPermF(top, f.permF(top))  # keeps the value, sizes the container once
            self._permf_size = top

    @property
    def sphere_ids(self) -> np.ndarray:
        """Body ids of the spheres of the flow domain (rows of the positions)."""
        return self._all_ids[self._sph]

    @property
    def radii(self) -> np.ndarray:
        """Radii of :attr:`sphere_ids` [m]."""
        return self._radius[self._sph]

    @property
    def dynamic_ids(self) -> np.ndarray:
        """Body ids that receive forces."""
        return self._dyn_ids

    def erase(self, ids: Iterable[int]) -> None:
        """Erase bodies from the scene (zeroing their permanent force first) and forget them.

        Raises ``ValueError`` naming the ids that are not bodies of the scene (the others are
        erased).
        """
        a = np.asarray(list(ids) if not isinstance(ids, np.ndarray) else ids)
        if a.size and (a.dtype == bool or not np.issubdtype(a.dtype, np.integer)):
            # int(True) is body 1: a mask passed as ids would erase bodies 0 and 1
            raise ValueError(
                f"erase() takes integer body ids, got {a.dtype} values "
                "(for a boolean mask pass np.flatnonzero(mask))"
            )
        ids = list(dict.fromkeys(int(i) for i in a.ravel()))  # each id once
        if not ids:
            return
        o = self._yade.O
        missing = []
        n = len(o.bodies)
        for i in ids:
            # only live ids reach erase: YADE 2023.02 segfaults on erase(-1) or erase(2**31-1)
            if 0 <= i < n and o.bodies[i] is not None and o.bodies.erase(i):
                o.forces.setPermF(i, (0.0, 0.0, 0.0))  # an erased id may be reused by YADE
            else:
                missing.append(i)
        ids = [i for i in ids if i not in missing]
        keep = ~np.isin(self._all_ids, ids)
        self._all_ids = self._all_ids[keep]
        self._radius = self._radius[keep]
        self._is_dyn = self._is_dyn[keep]
        self._derive()
        self.erased.extend(ids)
        if missing:
            raise ValueError(f"cannot erase bodies {missing}: no such bodies in the scene")

    # -- state ----------------------------------------------------------------------------

    def read_positions(self) -> np.ndarray:
        """Centres of :attr:`sphere_ids`, (N, 3) [m]: one bulk read per axis of ``read_axes``.

        Coordinates not in ``read_axes`` are NaN.
        """
        y = self._yade
        cd = y.utils.coordsAndDisplacements
        axes = self.read_axes
        cols = [cd(a)[0] for a in axes]
        # bodies added or erased behind our back (an erase and an append keep the count)
        if len(cols[0]) != len(self._all_ids) or len(y.O.bodies) != self._container_len:
            self.refresh()
            cols = [cd(a)[0] for a in axes]
        pos = np.full((len(self._all_ids), 3), np.nan)
        for a, col in zip(axes, cols, strict=True):
            pos[:, a] = col
        pos = pos[self._sph]
        if self.wrap_periodic and y.O.periodic:
            pos = np.mod(pos, np.asarray(tuple(y.O.cell.size)))
        return pos

    def read_velocities(self) -> np.ndarray:
        """Velocities of :attr:`dynamic_ids`, (n, 3) [m/s] (per-body reads)."""
        if not hasattr(self, "_dyn_states") or len(self._dyn_states) != len(self._dyn_ids):
            bodies = self._yade.O.bodies
            self._dyn_states = [bodies[i].state for i in self._dyn_id_list]
        out = np.empty((len(self._dyn_states), 3))
        for k, s in enumerate(self._dyn_states):
            v = s.vel
            out[k] = (v[0], v[1], v[2])
        return out

    # -- loop -----------------------------------------------------------------------------

    def update(self) -> None:
        """One coupling update (what the PyRunner runs)."""
        t0, c0 = time.perf_counter(), time.process_time()
        pos = self.read_positions()
        if self.on_state is not None:
            gone = self.on_state(self, pos)
            if gone is not None and len(gone):
                self.erase(gone)
                pos = self.read_positions()
        vel = self.read_velocities() if self.forces.needs_velocity else None
        t1 = time.perf_counter()
        f = self.forces(pos, self.radii, self._dyn_in_sph, vel)
        t2 = time.perf_counter()
        self.apply(f)
        t3 = time.perf_counter()
        self.last_positions, self.last_forces = pos, f
        st = self.stats
        st["calls"] += 1
        st["read"] += t1 - t0
        st["forces"] += t2 - t1
        st["apply"] += t3 - t2
        st["total"] += t3 - t0
        st["cpu"] += time.process_time() - c0

    def apply(self, forces: np.ndarray) -> None:
        """Set ``forces`` (n, 3) as the permanent forces of :attr:`dynamic_ids`."""
        self._presize()
        f = np.asarray(forces, dtype=float)
        if f.shape != (len(self._dyn_id_list), 3):
            raise ValueError(f"forces must have shape ({len(self._dyn_id_list)}, 3), got {f.shape}")
        sp = self._yade.O.forces.setPermF
        # one short-lived tuple per body: f.tolist() would keep N lists alive at once and
        # trigger the cyclic garbage collector (measured: 3x slower at N = 1e4)
        for i, x, y, z in zip(
            self._dyn_id_list, f[:, 0].tolist(), f[:, 1].tolist(), f[:, 2].tolist(), strict=True
        ):
            sp(i, (x, y, z))

    __call__ = update

    def install(self, *, first: bool = True, label: str | None = None):
        """Add the PyRunner to ``O.engines`` (first by default) and return it.

        The runner calls :meth:`update` through a name in ``__main__`` (PyRunner commands run
        in ``__main__``'s namespace).
        """
        import __main__

        y = self._yade
        setattr(__main__, self.name, self)
        runner = y.wrapper.PyRunner(
            command=f"{self.name}.update()",
            iterPeriod=self.every,
            initRun=True,
            label=label or self.name.lstrip("_"),
        )
        engines = list(y.O.engines)
        y.O.engines = [runner, *engines] if first else [*engines, runner]
        self.runner = runner
        return runner

    def uninstall(self) -> None:
        """Remove the PyRunner and zero the permanent forces this coupling set."""
        import __main__

        y = self._yade
        if self.runner is not None:
            label = self.runner.label
            y.O.engines = [e for e in y.O.engines if getattr(e, "label", None) != label]
            self.runner = None
        for i in self._dyn_id_list:
            y.O.forces.setPermF(i, (0.0, 0.0, 0.0))
        if getattr(__main__, self.name, None) is self:
            delattr(__main__, self.name)
