import os
import shutil
import subprocess
import sys

import pytest


def mpirun_cmd(n: int) -> list[str]:
    """mpirun prefix for n ranks (as root OpenMPI needs --allow-run-as-root)."""
    exe = shutil.which("mpirun") or shutil.which("mpiexec")
    if exe is None:
        pytest.skip("mpirun not found")
    cmd = [exe, "-n", str(n)]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-run-as-root")
    cmd.append("--oversubscribe")
    return cmd


def run_mpi(n: int, args: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    env = dict(
        os.environ,
        OMP_NUM_THREADS="1",
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
        OMPI_MCA_rmaps_base_oversubscribe="1",
    )
    return subprocess.run(
        mpirun_cmd(n) + [sys.executable] + args,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


@pytest.fixture
def mpirun():
    """``mpirun(n, args)``: run ``python args`` on n MPI ranks (CompletedProcess)."""
    return run_mpi
