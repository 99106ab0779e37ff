"""A resumable, fault-tolerant sweep over cases: one checksummed record file per case.

Layout of a dataset folder::

    OUT/
      .lock              fcntl lock held by the running sweep (holds its pid and host)
      sweep.json         settings of the dataset (resolution, clearance, mode, mesh settings)
      sweep.log          log of every run (appended)
      records/<case_id>.json

Every finished case is written as soon as it finishes, atomically and with a checksum (see
:mod:`._record`), by the sweep process only. A re-run skips the cases with a valid ``ok``
record (and, unless ``retry_failed``, those with a valid ``failed`` record) and recomputes the
rest, including any record that is truncated or fails its checksum. A killed sweep therefore
loses at most the cases that were being solved.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import logging
import math
import os
import socket
import statistics
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, wait
from datetime import UTC, datetime
from pathlib import Path

from dragnet.unitcells import RESOLUTIONS, GridCase, MeshParams

from ._cases import unique_cases
from ._record import (
    RecordError,
    _alike_names,
    _resolution_name,
    atomic_write_bytes,
    failed_record,
    mesh_params_dict,
    read_record,
    record_settings,
    write_record,
)

__all__ = ["Sweep", "SweepLocked", "SweepSummary", "sweep_lock", "scan_records", "EXECUTORS"]

log = logging.getLogger("dragnet.dataset")

EXECUTORS = ("local", "mpi")
LOCK_NAME = ".lock"
MANIFEST_NAME = "sweep.json"
LOG_NAME = "sweep.log"
RECORDS_DIR = "records"


class SweepLocked(RuntimeError):
    """Another sweep holds the lock of the dataset folder."""


@contextlib.contextmanager
def sweep_lock(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Hold ``out_dir/.lock`` (``fcntl.flock``, non-blocking) for the duration of the block.

    Raises
    ------
    SweepLocked
        When another process holds it; the message names its pid and host.
    """
    import fcntl

    path = Path(out_dir) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
            raise SweepLocked(
                f"another sweep is writing {path.parent} (lock {path} held by {holder}); "
                "wait for it to finish, or use another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock


def scan_records(out_dir: str | os.PathLike) -> tuple[dict[str, dict], dict[str, str]]:
    """Every record file of a dataset folder: ``(valid records by case_id, bad files -> why)``."""
    rdir = Path(out_dir) / RECORDS_DIR
    good, bad = {}, {}
    if not rdir.is_dir():
        return good, bad
    for p in sorted(rdir.glob("*.json")):
        if p.name.startswith("."):
            continue
        try:
            good[p.stem] = read_record(p)
        except RecordError as e:
            bad[p.name] = str(e)
    return good, bad


def _quantiles(values: list[float]) -> dict:
    vals = sorted(v for v in values if v is not None and math.isfinite(v))
    if not vals:
        return {"n": 0, "min": None, "p50": None, "p90": None, "p99": None, "max": None}
    import numpy as np

    q = np.percentile(vals, [0, 50, 90, 99, 100])
    return {
        "n": len(vals),
        **{k: float(v) for k, v in zip(("min", "p50", "p90", "p99", "max"), q, strict=True)},
    }


@dataclasses.dataclass
class SweepSummary:
    """What a sweep did.

    Attributes
    ----------
    out_dir : str
        Dataset folder.
    total : int
        Cases of this sweep.
    done : int
        Cases solved by this run (``ok``).
    failed : int
        Cases that failed in this run (recorded as ``failed``).
    skipped : int
        Cases skipped because they already had a valid ``ok`` record.
    skipped_failed : int
        Cases skipped because they already had a valid ``failed`` record (no ``retry_failed``).
    recomputed_corrupt : int
        Cases whose record file was invalid (truncated, checksum mismatch) and was recomputed.
    reflected : int
        Cases written by this run as the image of a solved ok record under a symmetry of the
        problem (``reflect``), not solved.
    balance_error : dict
        Quantiles (n, min, p50, p90, p99, max) of ``balance_error`` over the ``ok`` cases of
        the sweep (solved now or before).
    wall_time_s : float
        Duration of the run [s].
    failed_cases : list of str
        case_id of every case of the sweep whose record is ``failed``.
    left : list of str
        case_id of the cases this run left without an ``ok`` or ``failed`` record
        (``reflect``: the cases of an orbit whose source failed twice in the run, or whose
        image could not be made in its second pass); the next run solves them.
    settings : dict
        resolution, clearance, mode, stokes (other StokesParams fields), executor, workers,
        symmetry (mirror planes used where a cell has them), reflect (images of solved
        cells written).
    csv : str or None
        Consolidated CSV, when one was written.
    """

    out_dir: str
    total: int = 0
    done: int = 0
    failed: int = 0
    skipped: int = 0
    skipped_failed: int = 0
    recomputed_corrupt: int = 0
    reflected: int = 0
    balance_error: dict = dataclasses.field(default_factory=dict)
    wall_time_s: float = 0.0
    failed_cases: list = dataclasses.field(default_factory=list)
    left: list = dataclasses.field(default_factory=list)
    settings: dict = dataclasses.field(default_factory=dict)
    csv: str | None = None

    @property
    def complete(self) -> bool:
        """Every case of the sweep has an ``ok`` record."""
        return not self.failed_cases and not self.left

    def to_dict(self) -> dict:
        """Plain-JSON representation."""
        d = dataclasses.asdict(self)
        d["complete"] = self.complete
        return d

    def format(self) -> str:
        """A few human-readable lines."""
        be = self.balance_error
        lines = [
            f"sweep {self.out_dir}: {self.total} cases: {self.done} done, {self.failed} failed, "
            f"{self.skipped} skipped (ok), {self.skipped_failed} skipped (failed before), "
            f"{self.recomputed_corrupt} corrupt records recomputed; {self.wall_time_s:.1f} s",
        ]
        if self.reflected:
            lines[0] = lines[0].replace(" done,", f" done, {self.reflected} imaged (symmetry),")
        if be.get("n"):
            lines.append(
                f"  balance error over {be['n']} ok cases: min {be['min']:.2e}, median "
                f"{be['p50']:.2e}, p90 {be['p90']:.2e}, p99 {be['p99']:.2e}, max {be['max']:.2e}"
            )
        if self.failed_cases:
            shown = ", ".join(self.failed_cases[:10])
            more = f" (+{len(self.failed_cases) - 10} more)" if len(self.failed_cases) > 10 else ""
            lines.append(f"  failed: {shown}{more} (see {Path(self.out_dir) / LOG_NAME})")
        if self.left:
            lines.append(f"  left for the next run: {len(self.left)} cases")
        if self.csv:
            lines.append(f"  CSV: {self.csv}")
        return "\n".join(lines)


#: States of a case's record in a dataset folder (:meth:`Sweep.status`): ``ok`` and
#: ``failed`` at this sweep's settings; ``missing``, ``corrupt`` (unreadable or checksum
#: mismatch), ``other_settings`` (resolution name, clearance or mode differ) and
#: ``meshed_otherwise`` (the resolution's name now meshes the case's packing otherwise) and
#: ``stale_image`` (an image, ``reflected_from``, whose source is not a valid solved ``ok``
#: record at these settings, or holds other values now) are solved (or imaged anew) by the
#: next run; ``other_case`` (the record under this case id holds another packing, diameter or
#: position: case ids reused for other placements) stops a run.
CASE_STATES = (
    "ok",
    "failed",
    "missing",
    "corrupt",
    "other_settings",
    "meshed_otherwise",
    "stale_image",
    "other_case",
)
#: Largest difference [m] of a stored diameter or coordinate from its case's (case ids round
#: to 0.1 µm; a record of the same case matches to round-off).
PLACEMENT_TOL = 1e-12


@dataclasses.dataclass(frozen=True)
class SweepStatus:
    """Where a sweep stands (:meth:`Sweep.status`).

    Attributes
    ----------
    out_dir : str
        Dataset folder.
    total : int
        Cases of the sweep.
    to_run : int
        Cases the next run would solve.
    counts : dict of str to int
        Cases per record state (:data:`CASE_STATES`).
    mirror : dict of str to int
        ``ok`` records per ``mirror`` label (``none``: solved on the whole cell).
    estimated_s : float or None
        Worker time [s] the cases to run would take: for each, the median ``wall_time_s`` of
        the ``ok`` records of its packing solved as it would be (on its mirror planes with
        ``symmetry``, else whole), else of its packing; None when a packing has no record yet.
        Divide by the workers for the wall time; the records' times are those of their day's
        machine load (reflected records do not count: they were not solved).
    to_reflect : int
        Cases the next run would write as images of solved records instead of solving
        (``reflect``): at its start, or after the solve of their source.
    reflected : int
        ``ok`` records that are images of solved ones (``reflected_from``).
    """

    out_dir: str
    total: int
    to_run: int
    counts: dict
    mirror: dict = dataclasses.field(default_factory=dict)
    estimated_s: float | None = None
    to_reflect: int = 0
    reflected: int = 0

    @property
    def complete(self) -> bool:
        """Every case has an ``ok`` record at the sweep's settings."""
        return self.counts.get("ok", 0) == self.total

    def to_dict(self) -> dict:
        """Plain-JSON representation."""
        return dict(dataclasses.asdict(self), complete=self.complete)

    def format(self) -> str:
        """One human-readable line."""
        parts = ", ".join(
            f"{v} {k.replace('_', ' ')}"
            + (f" ({self.reflected} of them images)" if k == "ok" and self.reflected else "")
            for k, v in self.counts.items()
            if v
        )
        line = f"sweep {self.out_dir}: {self.total} cases: {parts or 'none'}; {self.to_run} to run"
        if self.to_reflect:
            line += f" and {self.to_reflect} to image"
        planes = {k: v for k, v in self.mirror.items() if k != "none" and v}
        if planes:
            line += " (ok on mirror planes: " + ", ".join(f"{v} {k}" for k, v in planes.items())
            line += ")"
        if self.to_run and self.estimated_s is not None:
            line += f", about {self.estimated_s / 3600:.1f} worker-hours by the records' times"
        return line


@contextlib.contextmanager
def _env(**values: str) -> Iterator[None]:
    """Set environment variables that are not set yet, for the block (workers inherit them)."""
    added = [k for k in values if k not in os.environ]
    for k in added:
        os.environ[k] = values[k]
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _placement(obj) -> str:
    """``packing d=… at (x, y, z)`` of a case or a record (for messages)."""
    get = obj.get if isinstance(obj, dict) else lambda k: getattr(obj, k)
    return f"{get('packing')} d={get('d')} at ({get('x')}, {get('y')}, {get('z')})"


def _same_placement(rec: dict, case: GridCase) -> bool:
    """Whether a record is of ``case``'s packing, diameter and position (fields it stores)."""
    if rec.get("packing") is not None and rec["packing"] != case.packing:
        return False
    for k in ("d", "x", "y", "z"):
        v = rec.get(k)
        if v is not None and not abs(float(v) - float(getattr(case, k))) <= PLACEMENT_TOL:
            return False
    return True


class _LocalPools:
    """``concurrent.futures.ProcessPoolExecutor`` of fresh (spawned) interpreters."""

    can_isolate = True

    def __init__(self, workers: int, mp_context: str, redirect: bool):
        if (
            int(os.environ.get("OMPI_COMM_WORLD_SIZE", "1")) > 1
            or int(os.environ.get("PMI_SIZE", "1")) > 1
        ):
            raise ValueError(
                "the local executor cannot run under mpirun; launch "
                "'mpirun -n K python -m mpi4py.futures -m dragnet generate ... --executor mpi'"
            )
        self.workers = workers
        self.mp_context = mp_context
        self.redirect = redirect

    @contextlib.contextmanager
    def pool(self, n: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from ._worker import init_local

        ctx = multiprocessing.get_context(self.mp_context)
        with _env(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1"):
            ex = ProcessPoolExecutor(
                n, mp_context=ctx, initializer=init_local, initargs=(os.getpid(), self.redirect)
            )
            try:
                yield ex
            except BaseException:
                # interrupted: do not wait for the cases in flight
                procs = list((getattr(ex, "_processes", None) or {}).values())
                ex.shutdown(wait=False, cancel_futures=True)
                for p in procs:
                    with contextlib.suppress(Exception):
                        p.terminate()
                raise
            else:
                ex.shutdown(wait=True)


class _MPIPools:
    """``mpi4py.futures.MPIPoolExecutor`` on the worker ranks of ``python -m mpi4py.futures``.

    Only that launch is supported: rank 0 runs the sweep, ranks 1..K-1 solve one case each at
    a time on COMM_SELF. (MPI_Comm_spawn of workers from a singleton is not used: with too few
    slots it fails in a background thread of mpi4py and the sweep would wait for ever.)
    """

    can_isolate = False
    _LAUNCH = (
        "launch 'mpirun -n K python -m mpi4py.futures -m dragnet generate ... "
        "--executor mpi' with K >= 2 (rank 0 runs the sweep, K-1 ranks solve)"
    )

    def __init__(self, workers: int, redirect: bool):
        from mpi4py import MPI

        from dragnet._compat import mpi4py_futures_shared_pool

        size = MPI.COMM_WORLD.Get_size()
        shared = mpi4py_futures_shared_pool()
        if shared is None:  # unknown mpi4py layout: trust the rank count
            shared = size > 1
        if not shared:
            raise ValueError(f"the MPI executor runs under mpi4py.futures only: {self._LAUNCH}")
        if size < 2:
            raise ValueError(f"the MPI executor needs worker ranks: {self._LAUNCH}")
        self.workers = size - 1
        self.redirect = redirect

    @contextlib.contextmanager
    def pool(self, n: int):
        from mpi4py.futures import MPIPoolExecutor

        ex = MPIPoolExecutor()
        try:
            yield ex
        except BaseException:
            ex.shutdown(wait=False, cancel_futures=True)
            raise
        else:
            ex.shutdown(wait=True)


def _mtime(p: Path) -> float:
    try:
        return p.stat().st_mtime
    except OSError:
        return time.time()


class Sweep:
    """A resumable sweep writing one record per case into ``out_dir/records``.

    Parameters
    ----------
    out_dir : path
        Dataset folder (created).
    cases : iterable of GridCase
        Cases (see :func:`grid_cases`, :func:`random_cases`, :func:`read_cases_csv`); exact
        repeats are dropped.
    resolution : str or MeshParams
        Mesh resolution.
    workers : int
        Worker processes of the local executor (the MPI executor uses its worker ranks).
    clearance : float
        Placement clearance [m] of every cell.
    mode : {"cell", "periodic"}
        Boundary conditions.
    executor : {"local", "mpi"}
        ``local``: :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` spawned
        interpreters. ``mpi``: :class:`mpi4py.futures.MPIPoolExecutor`, under
        ``mpirun -n K python -m mpi4py.futures -m dragnet generate ... --executor mpi``.
        Each case is solved on ``MPI.COMM_SELF`` of its worker either way.
    retry_failed : bool
        Also re-run the cases recorded as failed.
    progress : bool or None
        tqdm progress bar on stderr; None: when stderr is a terminal.
    stdout_to_stderr : bool
        Send the workers' stdout to stderr (``--json`` keeps stdout clean).
    mp_context : str
        multiprocessing start method of the local executor. ``spawn`` (default) starts clean
        interpreters that inherit neither MPI state nor the lock file.
    stokes_kw : dict, optional
        Other :class:`dragnet.stokes.StokesParams` fields (``mu``, ``dp``, ``solver``...).
    symmetry : bool
        Solve a cell whose small sphere is centred on a mirror plane (x = L/2, z = L/2) on the
        part the planes leave, and rebuild the whole cell's forces by reflection
        (``StokesParams(symmetry=True)``; 2.2–2.4 times faster for the same case). A
        way of solving, not a setting of the dataset: each record says what it used
        (``mirror``), and a re-run counts records solved either way as done (the two agree
        within the discretisation error, ``benchmarks/results/mirror_vs_whole.txt``).
        ``cell`` mode only.
    reflect : bool
        Solve one cell of each orbit of cases under the symmetries of the cell problem (the
        x <-> z swap and the mirror image in y = L/2 with the flow reversed, which map a cell
        and its Stokes flow onto another: :mod:`dragnet.dataset._symmetry`) and write the
        others' records as its images (:func:`~dragnet.dataset.reflect_record`,
        ``reflected_from``, ``reflection``) once it is ok. An orbit with a solved ok record
        is imaged at the start; else its first case to run in the sweep's order is solved
        (if that fails, the same run solves another case of the orbit, and images the failed
        one). Up to four cases per solve. A way of solving, like ``symmetry``: a re-run
        counts solved and imaged records alike. ``cell`` mode only.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike,
        cases: Iterable[GridCase],
        resolution: str | MeshParams = "production",
        workers: int = 1,
        clearance: float = 2e-5,
        mode: str = "cell",
        executor: str = "local",
        retry_failed: bool = False,
        progress: bool | None = None,
        stdout_to_stderr: bool = False,
        mp_context: str = "spawn",
        stokes_kw: dict | None = None,
        symmetry: bool = False,
        reflect: bool = False,
    ):
        if isinstance(resolution, str) and resolution not in RESOLUTIONS:
            raise ValueError(f"resolution={resolution!r} is not one of {sorted(RESOLUTIONS)}")
        if executor not in EXECUTORS:
            raise ValueError(f"executor={executor!r} is not one of {EXECUTORS}")
        if int(workers) < 1:
            raise ValueError(f"workers={workers!r} must be >= 1")
        clearance = float(clearance)
        if not (math.isfinite(clearance) and clearance >= 0):
            raise ValueError(f"clearance={clearance!r} must be a finite number >= 0")
        if mode not in ("cell", "periodic"):
            raise ValueError(f"mode={mode!r} is not one of ('cell', 'periodic')")
        # a worker checks that its parent is the sweep (it exits when the sweep dies): under
        # "forkserver" its parent is the server, and every case would be a dead worker
        if mp_context not in ("spawn", "fork"):
            raise ValueError(f"mp_context={mp_context!r} is not one of ('spawn', 'fork')")
        self.out_dir = Path(out_dir)
        self.cases = unique_cases(cases)
        self.resolution = resolution
        self.workers = int(workers)
        self.clearance = clearance
        self.mode = mode
        self.executor = executor
        self.retry_failed = bool(retry_failed)
        self.progress = progress
        self.stdout_to_stderr = bool(stdout_to_stderr)
        self.mp_context = mp_context
        self.stokes_kw = dict(stokes_kw or {})
        if "symmetry" in self.stokes_kw:
            raise ValueError(
                "stokes_kw symmetry: pass symmetry=True to the sweep (a way of solving, kept out "
                "of the dataset's settings)"
            )
        if not isinstance(symmetry, bool):
            raise ValueError(f"symmetry={symmetry!r} must be True or False")
        if symmetry and mode != "cell":
            raise ValueError(f"symmetry=True needs mode='cell', not mode={mode!r}")
        self.symmetry = symmetry
        if not isinstance(reflect, bool):
            raise ValueError(f"reflect={reflect!r} must be True or False")
        if reflect and mode != "cell":
            raise ValueError(f"reflect=True needs mode='cell', not mode={mode!r}")
        self.reflect = reflect
        from dragnet.stokes import StokesParams  # light: no dolfinx at import

        # fails here, on a bad field, rather than in every case
        fields = {f.name for f in dataclasses.fields(StokesParams)} - {"mode"}
        unknown = sorted(set(self.stokes_kw) - fields)
        if unknown:
            raise ValueError(
                f"stokes_kw {unknown} are not StokesParams fields; allowed: {sorted(fields)} "
                "(the mode is the mode argument)"
            )
        params = StokesParams(mode=mode, **self.stokes_kw)
        self._dp_mu = {"dp": params.dp, "mu": params.mu}  # stored in every record
        self._skeleton_planes: dict = {}  # (packing, L, radius) -> mirror planes (_planes_of)
        if params.dp == 0:
            raise ValueError(
                "stokes_kw dp=0.0: the datasets store drags divided by ΔP·L², so dp must be "
                "a nonzero pressure drop [Pa]"
            )

    @property
    def records_dir(self) -> Path:
        """Folder of the record files."""
        return self.out_dir / RECORDS_DIR

    # --- settings of the dataset ------------------------------------------------------------
    def _settings(self) -> dict:
        return {
            "resolution": _resolution_name(self.resolution),
            "clearance": self.clearance,
            "mode": self.mode,
            "stokes": self.stokes_kw,
        }

    def _check_manifest(self, write: bool = True, warn: bool = True) -> None:
        """Refuse a folder of other settings; write the manifest of a new one (``write``)."""
        path = self.out_dir / MANIFEST_NAME
        mine = self._settings()
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise ValueError(
                    f"{path} is unreadable ({e}); remove it to reuse the folder"
                ) from None
            theirs = {k: old.get(k) for k in mine}
            theirs["stokes"] = theirs["stokes"] or {}
            if theirs != mine:
                diff = {k: (theirs[k], mine[k]) for k in mine if theirs[k] != mine[k]}
                raise ValueError(
                    f"{self.out_dir} holds a dataset with other settings (dataset, this run): "
                    f"{diff}; use another --out"
                )
            mp = mesh_params_dict(self.resolution)
            theirs_mp = _with_defaults(old.get("mesh_params"))
            if theirs_mp is not None and theirs_mp != mp and mine["resolution"] == "custom":
                # a named resolution whose settings changed is that resolution, updated; two
                # custom settings are two datasets (resuming would recompute every record)
                raise ValueError(
                    f"{self.out_dir} holds a dataset of other custom mesh settings "
                    f"(dataset, this run): {theirs_mp} -> {mp}; use another --out"
                )
            stack, theirs_stack = stack_versions(), old.get("stack")
            if warn and theirs_stack and theirs_stack != stack:
                log.warning(
                    "%s was started with %s, this run uses %s: its records keep theirs (the "
                    "versions column), new ones may mesh and solve slightly differently",
                    self.out_dir,
                    theirs_stack,
                    stack,
                )
            if theirs_mp is not None and theirs_mp != mp:
                if warn:
                    log.warning(
                        "the mesh settings of resolution %r changed since the dataset was "
                        "started: %s -> %s (records meshed otherwise are recomputed)",
                        mine["resolution"],
                        theirs_mp,
                        mp,
                    )
                if write:
                    # the manifest says what the folder is being filled with now; the former
                    # settings stay in its history (each record stores its own anyway)
                    hist = list(old.get("mesh_params_history") or [])
                    hist.append(
                        dict(
                            mesh_params=old.get("mesh_params"),
                            until=datetime.now(UTC).isoformat(timespec="seconds"),
                        )
                    )
                    new = dict(old, mesh_params=mp, mesh_params_history=hist)
                    text = json.dumps(new, indent=1, sort_keys=True) + "\n"
                    atomic_write_bytes(path, text.encode())
            return
        if not write:
            return
        man = dict(
            mine,
            mesh_params=mesh_params_dict(self.resolution),
            created=datetime.now(UTC).isoformat(timespec="seconds"),
            stack=stack_versions(),
        )
        from dragnet import __version__

        man["dragnet"] = __version__
        atomic_write_bytes(path, (json.dumps(man, indent=1, sort_keys=True) + "\n").encode())

    def _clean_temp_files(self) -> None:
        # atomic writes of interrupted runs: records, the manifest and the consolidated CSV
        # (the folder's own ones only when old: a --consolidate-only may be writing its CSV)
        now = time.time()
        old = [p for p in self.out_dir.glob(".*.tmp") if now - _mtime(p) > 600]
        for p in [*self.records_dir.glob(".*.tmp"), *old]:
            with contextlib.suppress(OSError):
                p.unlink()
                log.info("removed the temporary file %s of an interrupted write", p.name)

    # --- running ------------------------------------------------------------------------------
    def _state(self, case: GridCase, mine: dict, quiet: bool = False) -> tuple[str, dict | None]:
        """What the folder holds for ``case``: one of :data:`CASE_STATES`, and its record."""
        path = self.records_dir / f"{case.case_id}.json"
        if not path.exists():
            return "missing", None
        try:
            rec = read_record(path)
        except RecordError as e:
            if not quiet:
                log.warning("invalid record, recomputing %s: %s", case.case_id, e)
            return "corrupt", None
        if not _same_placement(rec, case):
            if not quiet:
                log.warning("record %s holds another placement", case.case_id)
            return "other_case", rec
        why = _recompute_reason(rec, mine, self._dp_mu, self.resolution)
        if why is None and rec.get("status") == "ok" and rec.get("reflected_from"):
            why = self._image_problem(rec, mine)
        if why is not None:
            if not quiet:
                again = "made again" if why[0] == "stale_image" else "recomputing"
                log.warning("record %s: %s; %s", case.case_id, why[1], again)
            return why[0], rec
        return ("ok" if rec.get("status") == "ok" else "failed"), rec

    def _image_problem(self, rec: dict, mine: dict) -> tuple[str, str] | None:
        """Why an image record does not stand: ``("stale_image", reason)``, else None."""
        from ._symmetry import image_problem

        src_id = rec["reflected_from"]
        try:
            src = read_record(self.records_dir / f"{src_id}.json")
        except RecordError:
            src = None
        if src is not None and _recompute_reason(src, mine, self._dp_mu, self.resolution):
            return "stale_image", f"its source {src_id} is at other settings"
        why = image_problem(src, rec)
        return None if why is None else ("stale_image", why)

    def _classify(self, summary: SweepSummary) -> tuple[list[GridCase], list[float], set[str]]:
        todo, balance, failed_before = [], [], set()
        mine = record_settings(self._settings())
        clash = []
        for case in self.cases:
            state, rec = self._state(case, mine)
            if state == "other_case":
                clash.append(f"{case.case_id} ({_placement(rec)} stored, {_placement(case)} now)")
                continue
            if state == "corrupt":
                summary.recomputed_corrupt += 1
            if state == "ok":
                summary.skipped += 1
                if not rec.get("reflected_from"):  # an image repeats its source's
                    balance.append(rec.get("balance_error"))
            elif state == "failed" and not self.retry_failed:
                summary.skipped_failed += 1
                failed_before.add(case.case_id)
            else:
                todo.append(case)
        if clash:
            more = f" and {len(clash) - 3} more" if len(clash) > 3 else ""
            raise ValueError(
                f"{self.out_dir} holds records of other placements under {len(clash)} of these "
                f"case ids: {'; '.join(clash[:3])}{more}; give the cases other ids or use "
                "another --out"
            )
        return todo, balance, failed_before

    def _reflection_plan(
        self, todo: list[GridCase], mine: dict
    ) -> tuple[list[GridCase], list[tuple[GridCase, dict]], dict[str, list[GridCase]]]:
        """Split the cases to run by how they get their record (``reflect``).

        The cases of the sweep fall into orbits: the cells that the maps of
        :data:`~dragnet.dataset._symmetry.TRANSFORMS` take onto each other. An orbit with a
        solved ``ok`` record (at these settings: :meth:`_state`) gets images of it; else one
        of its cases to run is solved (the first in the sweep's order, one without a failed
        record if there is one) and the others are imaged once it is ok. Cases with a failed
        record that a run skips are imaged too (an image needs no solve).

        Returns ``(to solve, [(case, solved ok record)] to image now, {case_id to solve ->
        the cases to image once it is ok})``.
        """
        if not self.reflect:
            return todo, [], {}
        from ._symmetry import TRANSFORMS, image_key

        by_key: dict[tuple, list[GridCase]] = {}
        for c in self.cases:
            by_key.setdefault(image_key(c), []).append(c)
        order = {c.case_id: i for i, c in enumerate(todo)}
        planned: set[str] = set()
        solve, now, later = [], [], {}
        for case in todo:
            if case.case_id in planned:
                continue
            keys = dict.fromkeys(image_key(case, t) for t in (None, *TRANSFORMS))  # ordered
            orbit = {m.case_id: m for k in keys for m in by_key.get(k, ())}
            planned.update(orbit)
            members = sorted(
                (m for c, m in orbit.items() if c in order), key=lambda m: order[m.case_id]
            )
            solved, failed = None, []
            for c, m in orbit.items():
                if c not in order:
                    state, rec = self._state(m, mine, quiet=True)
                    if state == "ok" and not rec.get("reflected_from"):
                        solved = solved or rec
                    elif state == "failed":  # skipped as a solve, but an image is free
                        failed.append(m)
            if solved is not None:
                now += [(m, solved) for m in members + failed]
                continue
            first = members[0]
            if self.retry_failed and len(members) > 1:  # rather one that has not failed yet
                fresh = [m for m in members if self._state(m, mine, quiet=True)[0] != "failed"]
                first = fresh[0] if fresh else first
            solve.append(first)
            rest = [m for m in members if m is not first] + failed
            if rest:
                later[first.case_id] = rest
        return solve, now, later

    def status(self) -> SweepStatus:
        """Where the sweep stands, without solving, writing or locking anything.

        Returns
        -------
        SweepStatus
            Cases per state of their record (:data:`CASE_STATES`); the cases a run would
            solve are all but ``ok`` and, without ``retry_failed``, ``failed``.
        """
        self._check_manifest(write=False, warn=False)  # the same refusal as a run's
        mine = record_settings(self._settings())
        counts = dict.fromkeys(CASE_STATES, 0)
        reflected = 0
        mirror: dict[str, int] = {}
        times: dict[tuple, list] = {}
        todo = []
        for case in self.cases:
            state, rec = self._state(case, mine, quiet=True)
            counts[state] += 1
            if state == "ok":
                label = rec.get("mirror") or "none"
                mirror[label] = mirror.get(label, 0) + 1
                if rec.get("reflected_from"):
                    reflected += 1
                    continue  # its time is not a solve's
                t = rec.get("wall_time_s")
                if isinstance(t, int | float):
                    times.setdefault((case.packing, label), []).append(t)
                    times.setdefault((case.packing, None), []).append(t)
            elif state != "other_case" and (state != "failed" or self.retry_failed):
                todo.append(case)
        # a run stops on records of other placements: they are not counted as to run
        todo, now, later = self._reflection_plan(todo, mine)
        to_run = len(todo)
        med = {k: float(statistics.median(v)) for k, v in times.items()}
        est = 0.0
        for case in todo:
            t = med.get((case.packing, self._planes_of(case)), med.get((case.packing, None)))
            if t is None:
                est = None
                break
            est += t
        return SweepStatus(
            str(self.out_dir),
            len(self.cases),
            to_run,
            counts,
            mirror,
            est,
            # the images a run writes: of the cases to run, and of failed ones it skips
            to_reflect=len(now) + sum(len(v) for v in later.values()),
            reflected=reflected,
        )

    def _planes_of(self, case: GridCase) -> str:
        """The ``mirror`` label a run would give ``case`` (for the time estimate)."""
        if not self.symmetry:
            return "none"
        from dragnet.stokes._results import mirror_label  # light: no dolfinx
        from dragnet.unitcells import UnitCell
        from dragnet.unitcells._cell import _TOL

        # the test of UnitCell.mirror_planes (a run's): the skeleton symmetric in the plane
        # (once per packing) and the small sphere centred on it, to the same tolerance
        params = case.params(clearance=self.clearance)
        cache = self._skeleton_planes
        key = (case.packing, params.L, params.skeleton_radius)
        if key not in cache:
            cache[key] = UnitCell(dataclasses.replace(params, small=None)).mirror_planes()
        c, half = params.small.center, params.L / 2
        on = [cache[key][i] and abs(c[a] - half) <= _TOL * params.L for i, a in ((0, 0), (1, 2))]
        return mirror_label(on)

    def _task(self, case: GridCase) -> tuple:
        return (
            dataclasses.asdict(case),
            self.resolution,
            self.clearance,
            self.mode,
            dict(self.stokes_kw, symmetry=True) if self.symmetry else self.stokes_kw,
            self.stdout_to_stderr,
        )

    def _make_pools(self):
        if self.executor == "mpi":
            return _MPIPools(self.workers, self.stdout_to_stderr)
        return _LocalPools(self.workers, self.mp_context, self.stdout_to_stderr)

    def _drain(self, pools, queue: deque, n: int, on_record: Callable[[dict], None]) -> list:
        """Run the queued cases on a pool of ``n`` workers; the cases lost if it breaks."""
        from ._worker import work

        window = max(2 * n, 2)
        with pools.pool(n) as ex:
            pending: dict = {}
            while queue or pending:
                while queue and len(pending) < window:
                    case = queue.popleft()
                    try:
                        pending[ex.submit(work, self._task(case))] = case
                    except BrokenExecutor:
                        if not pending:  # broke with nothing in flight: this case is suspect
                            return [case]
                        # not started: back to the queue; the suspects are those in flight
                        queue.appendleft(case)
                        return self._collect(pending, on_record)
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                broken = False
                for fut in done:
                    case = pending.pop(fut)
                    try:
                        rec = fut.result()
                    except BrokenExecutor:
                        pending[fut] = case
                        broken = True
                        continue
                    except Exception as e:  # noqa: BLE001 - raised by the task itself
                        tb = "".join(traceback.format_exception(e))
                        rec = failed_record(
                            case, self.resolution, self.clearance, self.mode, e, tb=tb
                        )
                    on_record(rec)
                if broken:
                    return self._collect(pending, on_record)
        return []

    @staticmethod
    def _collect(pending: dict, on_record: Callable[[dict], None]) -> list:
        """After a pool broke: record the results that made it; return the cases lost."""
        wait(pending, timeout=60)
        lost = []
        for fut, case in pending.items():
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                on_record(fut.result())
            else:
                lost.append(case)
        return lost

    def _execute(self, pools, todo: list[GridCase], on_record: Callable[[dict], None]) -> None:
        n = pools.workers
        queue = deque(todo)
        while queue:
            lost = self._drain(pools, queue, n, on_record)
            if not lost:
                continue  # done, or the pool broke between cases: a new one takes the rest
            if not pools.can_isolate:
                raise RuntimeError(f"the MPI worker pool broke with {len(lost)} cases in flight")
            log.warning(
                "a worker process died; re-running its %d cases one by one: %s",
                len(lost),
                [c.case_id for c in lost],
            )
            for case in lost:
                if self._drain(pools, deque([case]), 1, on_record):
                    on_record(
                        failed_record(
                            case,
                            self.resolution,
                            self.clearance,
                            self.mode,
                            "WorkerDied: the worker process died while solving this case "
                            "(crash, out of memory or killed)",
                        )
                    )

    def run(self) -> SweepSummary:
        """Run the sweep (holding the lock) and return its :class:`SweepSummary`."""
        t0 = time.perf_counter()
        pools = self._make_pools()  # checks the launch before anything is written
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with sweep_lock(self.out_dir), self._logging():
            self.records_dir.mkdir(exist_ok=True)
            self._check_manifest(write=False)
            self._clean_temp_files()
            summary = SweepSummary(
                out_dir=str(self.out_dir),
                total=len(self.cases),
                settings=dict(
                    self._settings(),
                    executor=self.executor,
                    workers=self.workers,
                    symmetry=self.symmetry,
                ),
            )
            todo, balance, failed_ids = self._classify(summary)  # may refuse: nothing written
            self._check_manifest(warn=False)  # writes a new folder's (warned once above)
            summary.settings["workers"] = pools.workers
            summary.settings["reflect"] = self.reflect
            todo, reflect_now, reflect_later = self._reflection_plan(
                todo, record_settings(self._settings())
            )
            log.info(
                "sweep started: %d cases, %d to run, %d skipped (ok), %d skipped (failed); "
                "settings %s, executor %s, %d workers, mirror planes %s, pid %d",
                len(self.cases),
                len(todo),
                summary.skipped,
                summary.skipped_failed,
                self._settings(),
                self.executor,
                pools.workers,
                "used where the cell has them" if self.symmetry else "not used",
                os.getpid(),
            )
            if self.reflect:
                log.info(
                    "images of solved cells (symmetries): %d written now, %d after their "
                    "source's solve",
                    len(reflect_now),
                    sum(len(v) for v in reflect_later.values()),
                )

            unimaged: list[GridCase] = []  # to solve after all: their image could not be made
            orphans: list[GridCase] = []  # to run again: the solve of their source failed

            def reflected(case: GridCase, source: dict) -> None:
                from ._symmetry import reflect_record

                try:
                    rec = reflect_record(source, case, self.clearance)
                except Exception as e:  # noqa: BLE001 - the case is solved instead
                    log.warning(
                        "no image of %s for %s (%s: %s); solving it", source["case_id"],
                        case.case_id, type(e).__name__, e,
                    )  # fmt: skip
                    unimaged.append(case)
                    return
                write_record(self.records_dir, rec)
                summary.reflected += 1
                if rec["case_id"] in failed_ids:  # skipped as a solve, but now an image
                    summary.skipped_failed -= 1
                failed_ids.discard(rec["case_id"])
                log.info(
                    "ok %s: %s image of %s", rec["case_id"], rec["reflection"], source["case_id"]
                )

            for case, source in reflect_now:
                reflected(case, source)
            todo = todo + unimaged
            unimaged.clear()
            bar = self._bar(len(todo))

            def on_record(rec: dict) -> None:
                write_record(self.records_dir, rec)
                images = reflect_later.pop(rec["case_id"], [])
                if rec["status"] == "ok":
                    for image in images:
                        reflected(image, rec)
                elif images:
                    log.warning(
                        "%s failed: its images %s are run in a later pass",
                        rec["case_id"],
                        ", ".join(m.case_id for m in images),
                    )
                    # another cell of the orbit is solved, and this one imaged with the rest
                    failed_case = next(c for c in self.cases if c.case_id == rec["case_id"])
                    orphans.extend([*images, failed_case])
                if rec["status"] == "ok":
                    summary.done += 1
                    balance.append(rec.get("balance_error"))
                    failed_ids.discard(rec["case_id"])
                    log.info(
                        "ok %s: fem_drag %.6g, balance error %.2e, %d cells, %.1f s",
                        rec["case_id"],
                        rec["fem_drag"],
                        rec["balance_error"] or 0.0,
                        rec["n_cells"] or 0,
                        rec["wall_time_s"],
                    )
                else:
                    summary.failed += 1
                    failed_ids.add(rec["case_id"])
                    log.warning("failed %s: %s", rec["case_id"], rec["error"])
                if bar is not None:
                    bar.set_postfix(ok=summary.done, failed=summary.failed, refresh=False)
                    bar.update(1)

            try:
                if todo:
                    self._execute(pools, todo, on_record)
                # a second pass, with no images deferred to it: the cases whose image could not
                # be made, and those whose source failed (one of each orbit solved, the rest
                # imaged)
                if orphans or unimaged:
                    mine = record_settings(self._settings())
                    again, now2, later2 = self._reflection_plan(orphans, mine)
                    for case, source in now2:
                        reflected(case, source)
                    reflect_later.update(later2)
                    again += unimaged
                    orphans.clear()
                    unimaged.clear()
                    if bar is not None:
                        bar.total += len(again)
                        bar.refresh()
                    self._execute(pools, again, on_record)
                mine = record_settings(self._settings())
                left = {m.case_id: m for v in reflect_later.values() for m in v}
                left.update({m.case_id: m for m in orphans + unimaged})
                summary.left = sorted(
                    c
                    for c, m in left.items()
                    if self._state(m, mine, quiet=True)[0] not in ("ok", "failed")
                )
                if summary.left:
                    log.warning(
                        "%d cases left without a record for the next run: %s",
                        len(summary.left),
                        ", ".join(summary.left[:10]),
                    )
            except BaseException as e:
                log.warning(
                    "sweep interrupted (%s): %d done, %d failed so far",
                    type(e).__name__,
                    summary.done,
                    summary.failed,
                )
                raise
            finally:
                if bar is not None:
                    bar.close()
            summary.balance_error = _quantiles(balance)
            order = {c.case_id: i for i, c in enumerate(self.cases)}
            summary.failed_cases = sorted(failed_ids, key=order.get)
            summary.wall_time_s = time.perf_counter() - t0
            log.info("sweep finished: %s", summary.format().replace("\n", ";"))
        return summary

    def _bar(self, total: int):
        show = self.progress if self.progress is not None else sys.stderr.isatty()
        if not show or total == 0:
            return None
        from tqdm import tqdm

        return tqdm(
            total=total,
            desc="generate",
            unit="case",
            file=sys.stderr,
            dynamic_ncols=True,
            mininterval=0.5 if sys.stderr.isatty() else 10.0,
            smoothing=0.1,
        )

    @contextlib.contextmanager
    def _logging(self) -> Iterator[None]:
        handler = logging.FileHandler(self.out_dir / LOG_NAME, encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
        handler.setLevel(logging.INFO)
        old_level = log.level
        if log.getEffectiveLevel() > logging.INFO:
            log.setLevel(logging.INFO)
        log.addHandler(handler)
        try:
            yield
        finally:
            log.removeHandler(handler)
            handler.close()
            log.setLevel(old_level)


def _with_defaults(mesh_params):
    """A stored ``mesh_params`` dict completed with the defaults of fields added since.

    Settings written before a :class:`MeshParams` field existed meant its default (the
    behaviour of then), so they compare equal to the same settings written now.
    """
    if not isinstance(mesh_params, dict):
        return mesh_params
    mp = _stored_mesh_params(mesh_params)
    return mesh_params if mp is None else dataclasses.asdict(mp)


def _recompute_reason(
    rec: dict, settings: dict | None, dp_mu: dict | None, resolution: str | MeshParams | None
) -> tuple[str, str] | None:
    """Why a sweep would recompute a valid record of its case: ``(state, reason)``, else None.

    ``state`` is ``other_settings`` (``settings``, as :func:`record_settings` gives them, or
    ``dp_mu`` differ) or ``meshed_otherwise`` (``resolution`` meshes the record's packing
    otherwise now); a ``None`` argument is not compared. One rule for runs, ``--status`` and
    consolidation.
    """
    if settings is not None and record_settings(rec) != settings:
        return (
            "other_settings",
            f"settings {record_settings(rec)} differ from the folder's {settings}",
        )
    stored = {k: rec.get(k) for k in ("dp", "mu")}
    if dp_mu is not None and any(v is not None and v != dp_mu[k] for k, v in stored.items()):
        # the manifest says the same, but it may have been removed or rewritten
        return "other_settings", f"solved with {stored}, the sweep uses {dp_mu}"
    packing = rec.get("packing")
    if resolution is not None and packing and not _meshed_alike(rec, packing, resolution):
        name = rec.get("resolution")
        return "meshed_otherwise", f"meshed otherwise than resolution {name!r} now meshes {packing}"
    return None


def _meshed_alike(rec: dict, packing: str, resolution: str | MeshParams) -> bool:
    """Whether a record's stored mesh settings mesh ``packing`` as ``resolution`` does now."""
    raw = rec.get("mesh_params")
    if raw is None or raw == "":  # settings not stored (older records): the name decides
        return True
    stored = _stored_mesh_params(raw)
    if stored is None:  # stored, but not valid settings now: not known to be alike
        return False
    mine = RESOLUTIONS[resolution] if isinstance(resolution, str) else resolution
    return stored.for_packing(packing) == mine.for_packing(packing)


#: The libraries whose version changes a mesh or a solve (compared as major.minor).
STACK = ("dolfinx", "gmsh", "petsc")


def stack_versions(versions=None) -> dict[str, str]:
    """``{"dolfinx": "0.5", "gmsh": "4.8", "petsc": "3.18"}``: major.minor of :data:`STACK`.

    ``versions`` is a record's ``versions`` (a dict or its JSON text); None: those installed,
    read without importing them (importing petsc4py or dolfinx in the master of an MPI
    executor would initialise PETSc on a communicator whose other ranks never join: a hang).
    """
    if versions is None:
        versions = _installed_stack()
    elif isinstance(versions, str):
        try:
            versions = json.loads(versions) if versions else {}
        except json.JSONDecodeError:
            versions = {}
    return {k: ".".join(str(versions[k]).split(".")[:2]) for k in STACK if k in versions}


def _installed_stack() -> dict[str, str]:
    """Versions of :data:`STACK` from the installed metadata and files, no import."""
    import importlib.metadata
    import importlib.util
    import re

    out = {}
    for key, dist in (("dolfinx", "fenics-dolfinx"), ("petsc", "petsc4py")):
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            out[key] = importlib.metadata.version(dist)  # petsc4py X.Y matches PETSc X.Y
    with contextlib.suppress(Exception):
        spec = importlib.util.find_spec("gmsh")  # a top-level module: not imported
        text = Path(spec.origin).read_text(errors="replace") if spec and spec.origin else ""
        m = re.search(r'GMSH_API_VERSION\s*=\s*"([0-9][0-9.]*)"', text)
        if m:
            out["gmsh"] = m.group(1)
    return out


def _stored_mesh_params(mesh_params) -> MeshParams | None:
    """Stored mesh settings (dict or JSON text) as :class:`MeshParams`; None if not valid.

    Fields unknown to this :class:`MeshParams` are dropped, missing ones take their defaults.
    """
    if isinstance(mesh_params, str):
        try:
            mesh_params = json.loads(mesh_params)
        except json.JSONDecodeError:
            return None
    if not isinstance(mesh_params, dict):
        return None
    known = {f.name for f in dataclasses.fields(MeshParams)}
    try:
        return MeshParams(**{k: v for k, v in mesh_params.items() if k in known})
    except (TypeError, ValueError):
        return None


def _name_of(mesh_params, packing: str | None = None, prefer: str | None = None) -> str:
    """The :data:`RESOLUTIONS` name of stored mesh settings (dict or JSON text), else custom.

    With ``packing``, the name of a resolution that meshes that packing alike, ``prefer`` if
    it does (:func:`._record._resolution_name`).
    """
    mp = _stored_mesh_params(mesh_params)
    return "custom" if mp is None else _resolution_name(mp, packing, prefer)


def _folder_name(out_dir: Path, good: dict, man: dict | None) -> str | None:
    """The one resolution name that fits every record of a dataset folder.

    A name fits a record when it meshes the record's packing as the record's own
    ``mesh_params`` do. A setting refined for some packings only meshes the others as before,
    so one record may fit several names: when ``production`` moves to settings finer on SC
    only and its former ones are renamed, an FCC record fits both names, an SC record of the
    former settings only the new name of these, and their folder that one. Among the names
    fitting all records: the manifest's,
    else the one most records carry, else that of exactly some record's settings, else the
    first in :data:`RESOLUTIONS` order. Records without mesh settings (failed before
    2026-12-21) take the folder's name; a folder of none names itself after the manifest's
    settings. ``None`` when there is nothing to name.

    Raises
    ------
    ValueError
        When no name fits all records (they were computed with different settings; records
        of settings that no name denotes all count as ``custom``).
    """
    fits: list[str] | None = None
    own, exact = {}, []
    for cid in sorted(good):
        rec = good[cid]
        if not rec.get("mesh_params"):
            continue
        mp = _stored_mesh_params(rec["mesh_params"])
        packing = rec.get("packing")
        if mp is None:  # settings this MeshParams cannot read: no name denotes them
            own[cid], alike = "custom", ["custom"]
        else:
            exact.append(_resolution_name(mp))  # the name of exactly these, else "custom"
            alike = (_alike_names(mp, packing) if packing in ("SC", "BCC", "FCC") else []) or [
                exact[-1]
            ]
            own[cid] = _resolution_name(mp, packing, rec.get("resolution"))
        fits = alike if fits is None else [n for n in fits if n in alike]
    if fits is None:
        # the manifest's settings are those of the sweep's start: they name a folder of no
        # (successful) records only
        return _name_of(man["mesh_params"]) if man and man.get("mesh_params") else None
    if not fits:
        raise ValueError(f"{out_dir} mixes records of resolutions {sorted(set(own.values()))}")
    if man and man.get("resolution") in fits:
        return man["resolution"]
    held = [good[cid].get("resolution") for cid in own if good[cid].get("resolution") in fits]
    if held:
        return max(fits, key=held.count)
    return next((n for n in exact if n in fits), fits[0])


def relabel_resolutions(out_dir: str | os.PathLike) -> dict[str, int]:
    """Give every record of a dataset folder the resolution name of its own mesh settings.

    Names of :data:`dragnet.unitcells.RESOLUTIONS` may move to other settings (the first
    production setting is ``production-v1`` since ``production`` names a finer one); a record
    keeps the ``mesh_params`` it was computed with, so its name follows from them. Rewrites the
    records whose name differs (atomically, fresh checksum) and the manifest, under the
    folder's lock; idempotent.

    Returns
    -------
    dict
        ``{"relabelled": n, "unchanged": n, "invalid": n}`` (invalid files are left alone).

    Raises
    ------
    SweepLocked
        When a sweep is writing the folder.
    ValueError
        When the folder's records were computed with different mesh settings.
    """
    out_dir = Path(out_dir)
    counts = {"relabelled": 0, "unchanged": 0, "invalid": 0}
    with sweep_lock(out_dir):
        good, bad = scan_records(out_dir)
        counts["invalid"] = len(bad)
        path = out_dir / MANIFEST_NAME
        man = json.loads(path.read_text()) if path.exists() else None
        name = _folder_name(out_dir, good, man)
        for rec in good.values():
            if name is None or rec.get("resolution") == name:
                counts["unchanged"] += 1
                continue
            write_record(out_dir / RECORDS_DIR, dict(rec, resolution=name))
            counts["relabelled"] += 1
        if man is not None and name is not None and man.get("resolution") != name:
            man["resolution"] = name
            text = json.dumps(man, indent=1, sort_keys=True) + "\n"
            atomic_write_bytes(path, text.encode())
    log.info("%s: %s", out_dir, counts)
    return counts
