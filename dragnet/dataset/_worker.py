"""What runs in a worker process (local pool or MPI rank): set-up and one task.

This module imports nothing heavy at import time, so that the worker's set-up (thread counts,
stdout) happens before numpy, PETSc or gmsh are loaded. Tasks are plain tuples for the same
reason: unpickling them imports nothing.
"""

from __future__ import annotations

import os
import signal
import sys

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_ready = False


def _one_thread_each() -> None:
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")


def _petsc_on_comm_self() -> None:
    """Initialise PETSc on ``MPI.COMM_SELF`` before anything imports it.

    petsc4py initialises PETSc on ``COMM_WORLD`` by default, which is collective: in an
    mpi4py.futures worker rank (rank 0 runs the sweep and never joins) that hangs for ever.
    """
    if "petsc4py.PETSc" in sys.modules:
        from petsc4py import PETSc

        if PETSc.COMM_WORLD.getSize() != 1:
            raise RuntimeError(
                "PETSc was initialised on a multi-rank COMM_WORLD before the "
                "worker set-up; a worker must solve on COMM_SELF"
            )
        return
    import petsc4py
    from mpi4py import MPI

    petsc4py.init(comm=MPI.COMM_SELF)


def _die_with_parent(parent_pid: int) -> None:
    """Linux: get SIGKILL when the sweep process dies (a killed sweep leaves no orphans)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort
        return
    if os.getppid() != parent_pid:  # the parent died before prctl
        os._exit(1)


def init_local(parent_pid: int, stdout_to_stderr: bool) -> None:
    """Initializer of a local pool worker."""
    global _ready
    _one_thread_each()
    _die_with_parent(parent_pid)
    _petsc_on_comm_self()
    # Ctrl-C goes to the whole process group: the sweep process handles it, workers ignore it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if stdout_to_stderr:
        sys.stdout.flush()
        os.dup2(2, 1)
    _ready = True


def _lazy_setup(stdout_to_stderr: bool) -> None:
    """Set-up of an MPI worker (mpi4py's shared pool runs no initializer), on its first task."""
    global _ready
    if _ready:
        return
    _one_thread_each()
    _petsc_on_comm_self()
    if stdout_to_stderr:
        sys.stdout.flush()
        os.dup2(2, 1)
    _ready = True


def work(task: tuple) -> dict:
    """Solve one case: ``task = (case fields dict, resolution, clearance, mode, kw, redirect)``."""
    case, resolution, clearance, mode, kw, redirect = task
    _lazy_setup(redirect)
    _inject_fault(case["case_id"])
    from ._record import run_case

    return run_case(case, resolution, clearance, mode, **kw)


#: Testing hook: ``crash:<case_id>`` kills the worker (SIGKILL) when it gets that case,
#: ``raise:<case_id>`` makes the task raise. Used by the fault-tolerance tests only.
FAULT_ENV = "DRAGNET_GENERATE_FAULT"


def _inject_fault(cid: str) -> None:
    fault = os.environ.get(FAULT_ENV, "")
    kind, _, target = fault.partition(":")
    if not fault or target != cid:
        return
    if kind == "crash":
        os.kill(os.getpid(), signal.SIGKILL)
    if kind == "raise":
        raise RuntimeError(f"injected failure ({FAULT_ENV}={fault})")
