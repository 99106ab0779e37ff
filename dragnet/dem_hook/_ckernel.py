"""The compiled box-sum kernel (``_kernel.c``): build on first use, find, load with ctypes.

The shared library is named after a hash of the C source and the compiler flags,
``_kernel-<sha12>.so``, so an edited source never loads a stale library. It is looked for, and
built if missing, in the package directory when that is writable, else in the user cache
(``$XDG_CACHE_HOME/dragnet`` or ``~/.cache/dragnet``). Building compiles into a temporary file
next to the target and renames it into place (``os.replace``, atomic: two processes building at
once both end with a complete library). Nothing is compiled at import: :func:`load` does it on
the first call (``./run setup`` calls it once, ``python -m dragnet.dem_hook._ckernel``).

``DRAGNET_KERNEL`` chooses the implementation of the box sums: ``auto`` (default: the C kernel
if it can be built, else one warning and the numpy path), ``c`` (the C kernel or an error) or
``numpy``. The compiler is ``$CC`` if set, else ``cc``, ``gcc`` or ``clang`` on ``PATH``.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import logging
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

__all__ = [
    "KernelUnavailable",
    "box_sums",
    "build",
    "kernel_mode",
    "library_path",
    "load",
    "nearest_large",
    "release",
    "threads",
]

log = logging.getLogger(__name__)

SOURCE = Path(__file__).with_name("_kernel.c")
#: No -march=native: the library must give the same results on every x86-64 / arm64 machine
#: (the vectorised loops carry AVX2 / AVX-512 clones chosen at load time, which compute the same
#: values); -ffp-contract=off: no fused multiply-adds (clang contracts by default);
#: -fno-math-errno, -fno-trapping-math: sqrt and selects vectorise (no errno, no FP traps, which
#: nothing reads); none of them changes a value.
CFLAGS = (
    *("-O3", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off"),
    *("-fno-math-errno", "-fno-trapping-math", "-pthread"),
)
LIBS = ("-lm",)
_ABI = 3
_MODES = ("auto", "c", "numpy")

_lock = threading.Lock()
_state: dict = {"lib": None, "tried": False, "error": None}


class KernelUnavailable(RuntimeError):
    """The C kernel could not be built or loaded (raised only with ``DRAGNET_KERNEL=c``)."""


def kernel_mode() -> str:
    """``DRAGNET_KERNEL`` (``auto``, ``c`` or ``numpy``; default ``auto``)."""
    v = os.environ.get("DRAGNET_KERNEL", "auto").strip().lower() or "auto"
    if v not in _MODES:
        raise ValueError(f"DRAGNET_KERNEL={v!r} must be one of {_MODES}")
    return v


def _tag() -> str:
    h = hashlib.sha256(SOURCE.read_bytes())
    h.update(" ".join(CFLAGS + LIBS).encode())
    return h.hexdigest()[:12]


def _suffix() -> str:
    return ".dll" if sys.platform == "win32" else ".so"


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "dragnet"


def _package_dir() -> Path:
    return SOURCE.parent


def _dirs() -> list[Path]:
    return [_package_dir(), _cache_dir()]


def library_path() -> Path | None:
    """Path of an existing library for the current source, or None."""
    name = f"_kernel-{_tag()}{_suffix()}"
    for d in _dirs():
        p = d / name
        if p.is_file():
            return p
    return None


def _compiler() -> list[str] | None:
    cc = os.environ.get("CC", "").strip()
    if cc:
        return shlex.split(cc)  # e.g. CC="ccache gcc"
    for c in ("cc", "gcc", "clang"):
        p = shutil.which(c)
        if p:
            return [p]
    return None


def _writable(d: Path) -> bool:
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(d, os.W_OK | os.X_OK)


def build(force: bool = False) -> Path:
    """Compile the kernel if needed; return the library's path (raise KernelUnavailable)."""
    name = f"_kernel-{_tag()}{_suffix()}"
    if not force:
        p = library_path()
        if p is not None:
            return p
    cc = _compiler()
    if cc is None:
        raise KernelUnavailable("no C compiler (set CC, or install cc/gcc/clang)")
    errors = []
    for d in _dirs():
        if not _writable(d):
            errors.append(f"{d}: not writable")
            continue
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=d)
        except OSError as e:
            errors.append(f"{d}: {e}")
            continue
        os.close(fd)
        cmd = [*cc, *CFLAGS, "-o", tmp, str(SOURCE), *LIBS]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            if p.returncode != 0:
                raise KernelUnavailable(
                    f"compiling {SOURCE.name} failed ({' '.join(cmd)}):\n{p.stderr.strip()}"
                )
            os.chmod(tmp, 0o755)
            target = d / name
            os.replace(tmp, target)
        except (OSError, subprocess.SubprocessError) as e:
            errors.append(f"{d}: {e}")
            continue
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        log.debug("built %s", target)
        if d == _package_dir():  # libraries of older sources (the user cache may serve others)
            for old in d.glob(f"_kernel-*{_suffix()}"):
                if old.name != name:
                    with contextlib.suppress(OSError):
                        old.unlink()
        return target
    raise KernelUnavailable("could not build the C kernel: " + "; ".join(errors))


def _bind(path: Path):
    lib = ctypes.CDLL(str(path))
    lib.dn_abi.restype = ctypes.c_int
    lib.dn_abi.argtypes = []
    if lib.dn_abi() != _ABI:
        raise OSError(f"{path}: ABI {lib.dn_abi()} != {_ABI}")
    f64 = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    i64 = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
    u8 = np.ctypeslib.ndpointer(dtype=np.uint8, flags="C_CONTIGUOUS")
    lib.dn_box_sums.restype = ctypes.c_int
    lib.dn_box_sums.argtypes = [
        *(ctypes.c_int64, f64, f64, u8, ctypes.c_int64, i64, f64, f64, ctypes.c_int)
    ]
    lib.dn_release.restype = None
    lib.dn_release.argtypes = []
    lib.dn_nearest_large.restype = ctypes.c_int
    lib.dn_nearest_large.argtypes = [
        *(ctypes.c_int64, f64, f64),
        *(ctypes.c_int64, i64, ctypes.c_int64, i64, ctypes.c_double, i64, ctypes.c_int),
    ]
    return lib


def load():
    """The loaded kernel (building it if needed), or None if unavailable or not chosen.

    With ``DRAGNET_KERNEL=c`` a failure raises :class:`KernelUnavailable`; with ``auto`` it logs
    one warning (per process) and returns None, so that callers use the numpy path.
    """
    mode = kernel_mode()
    if mode == "numpy":
        return None
    with _lock:
        if not _state["tried"]:
            _state["tried"] = True
            try:
                try:
                    _state["lib"] = _bind(build())
                except OSError:  # an unloadable library (truncated, foreign): rebuild once
                    _state["lib"] = _bind(build(force=True))
            except (KernelUnavailable, OSError) as e:
                _state["error"] = str(e)
                if mode == "auto":
                    log.warning("dragnet C kernel unavailable, using the numpy path: %s", e)
        lib, err = _state["lib"], _state["error"]
    if lib is None and mode == "c":
        raise KernelUnavailable(f"DRAGNET_KERNEL=c but the C kernel is unavailable: {err}")
    return lib


def _reset():
    """Forget the loaded kernel (tests)."""
    with _lock:
        _state.update(lib=None, tried=False, error=None)


def threads(value=None) -> int:
    """Threads of the kernel, an integer >= 1.

    ``value`` if given, else ``DRAGNET_THREADS``, else the cores this process may run on
    (``os.sched_getaffinity``), at most 8. Small calls (fewer than ~512 boxes per thread)
    use fewer threads. Raises ValueError for a value that is not an integer >= 1.
    """
    if value is None:
        env = os.environ.get("DRAGNET_THREADS", "").strip()
        if not env:
            try:
                return max(1, min(8, len(os.sched_getaffinity(0))))
            except (AttributeError, OSError):  # not on Linux
                return max(1, min(8, os.cpu_count() or 1))
        try:
            t = int(env)
        except ValueError:
            t = 0
        if t < 1:
            raise ValueError(f"DRAGNET_THREADS={env!r} must be an integer >= 1")
        return t
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"threads={value!r} must be an integer >= 1")
    return int(value)


def box_sums(lib, y, r, large, centre, half, nthreads=None) -> np.ndarray:
    """The 5 box sums of :func:`dragnet.dem_hook._features._box_sums` (single frame), (5, M).

    An assembly whose particles leave empty gaps wider than any box's reach (a particle thrown
    far from the packing, two separate packings) is summed group by group
    (:func:`_independent_groups`): the kernel's cell grids span the bounding box of their
    spheres with at most ~2 cells per sphere, so one distant particle would otherwise put
    nearly all the others in one cell (~35x slower at 64k particles, same values).
    """
    y = np.ascontiguousarray(y, dtype=np.float64)
    r = np.ascontiguousarray(r, dtype=np.float64)
    lg = np.ascontiguousarray(large, dtype=np.uint8)
    c = np.ascontiguousarray(centre, dtype=np.int64)
    h = np.ascontiguousarray(half, dtype=np.float64)
    m = len(c)
    out = np.empty((5, m))
    nt = threads(nthreads)
    groups = _independent_groups(y, r, lg, c, h)
    if groups is None:
        _call_box_sums(lib, y, r, lg, c, h, out, nt)
        return out
    label = np.empty(len(y), dtype=np.int64)
    local = np.empty(len(y), dtype=np.int64)
    for g, idx in enumerate(groups):
        label[idx] = g
        local[idx] = np.arange(len(idx))
    lab = label[c]
    order = np.argsort(lab, kind="stable")  # the boxes of each group, in their given order
    bounds = np.searchsorted(lab[order], np.arange(len(groups) + 1))
    for g, idx in enumerate(groups):
        boxes = order[bounds[g] : bounds[g + 1]]
        if len(boxes) == 0:
            continue
        part = np.empty((5, len(boxes)))
        _call_box_sums(
            lib,
            np.ascontiguousarray(y[idx]),
            np.ascontiguousarray(r[idx]),
            np.ascontiguousarray(lg[idx]),
            np.ascontiguousarray(local[c[boxes]]),
            np.ascontiguousarray(h[boxes]),
            part,
            nt,
        )
        out[:, boxes] = part
    return out


def _call_box_sums(lib, y, r, lg, c, h, out, nt) -> None:
    rc = lib.dn_box_sums(len(y), y, r, lg, len(c), c, h, out, nt)
    if rc != 0:
        raise MemoryError("dragnet C kernel: out of memory")


def _grids_fit(y, r, lg, hmax: float) -> bool:
    """Whether the kernel's grids (large and small spheres) fit cells as wide as a box's reach.

    The kernel caps a grid at ``2 n + 64`` cells over its spheres' bounding box; while a
    reach-wide cell fits under that cap, the cap does not coarsen the grid. The bounding box
    of all spheres is tried first (it holds both groups': one pass in the usual case).
    """
    if len(y) < 2:
        return True
    reach = hmax + float(r.max())
    if not reach > 0.0:
        return True
    n_large = int(np.count_nonzero(lg))
    if _cells(y, reach) <= 2.0 * min(n_large, len(y) - n_large) + 64.0:
        return True
    for mask in (lg != 0, lg == 0):
        n = int(mask.sum())
        if n >= 2 and _cells(y[mask], reach) > 2.0 * n + 64.0:
            return False
    return True


def _cells(pts, w: float) -> float:
    """Cells of side ``w`` over the bounding box of ``pts``.

    Column by column: numpy's reduction over axis 0 of an (N, 3) array is ~7x slower.
    """
    return math.prod((pts[:, k].max() - pts[:, k].min()) / w + 1.0 for k in range(3))


def _independent_groups(y, r, lg, c, h):
    """Particle groups that no box of one can reach into another, or None if one suffices.

    A box centred on particle ``i`` meets sphere ``j`` only if their intervals
    ``[y - e, y + e]`` overlap on every axis, with ``e`` the larger of a particle's radius and
    the largest half side of any box (a bound of its own box's); a gap between the sorted
    intervals on any axis therefore separates two groups exactly. Parts are split again (on
    every axis) until their grids fit (:func:`_grids_fit`) or no gap is left; each keeps its
    particles in their given order.
    """
    hmax = float(h.max()) if len(h) else 0.0
    if len(y) < 2 or _grids_fit(y, r, lg, hmax):
        return None
    e = np.maximum(r, hmax)
    stack, done = [np.arange(len(y))], []
    while stack:
        idx = stack.pop()
        if len(idx) < 2 or _grids_fit(y[idx], r[idx], lg[idx], hmax):
            done.append(idx)
            continue
        for k in range(3):
            lo, hi = y[idx, k] - e[idx], y[idx, k] + e[idx]
            order = np.argsort(lo, kind="stable")
            reach = np.maximum.accumulate(hi[order])
            cuts = np.flatnonzero(lo[order][1:] > reach[:-1]) + 1
            if len(cuts):
                stack.extend(idx[np.sort(part)] for part in np.split(order, cuts))
                break
        else:
            done.append(idx)  # sparse but connected: one group
    return done if len(done) > 1 else None


def release() -> None:
    """Free the scratch memory the kernel keeps between calls (if it is loaded).

    The kernel keeps the scratch memory of a call (cell grids, orders, thread buffers) for the
    next one, up to about twice what the largest call so far needed (~200 bytes per sphere and
    ~24 per box and thread); after ``release()`` the next call allocates it again. Public as
    :func:`dragnet.dem_hook.release_kernel_memory`.
    """
    with _lock:
        lib = _state["lib"]
    if lib is not None:
        lib.dn_release()


def nearest_large(lib, x, r, large_idx, query, tol: float, nthreads=None) -> np.ndarray:
    """:func:`dragnet.dem_hook._features._nearest_large` for ``len(large_idx) >= 1``, (M,)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    r = np.ascontiguousarray(r, dtype=np.float64)
    li = np.ascontiguousarray(large_idx, dtype=np.int64)
    q = np.ascontiguousarray(query, dtype=np.int64)
    out = np.empty(len(q), dtype=np.int64)
    rc = lib.dn_nearest_large(
        len(x), x, r, len(li), li, len(q), q, float(tol), out, threads(nthreads)
    )
    if rc != 0:
        raise MemoryError("dragnet C kernel: out of memory")
    return out.astype(np.intp, copy=False)


def main(argv=None) -> int:
    """``python -m dragnet.dem_hook._ckernel``: build the kernel and print its path."""
    try:
        p = build()
        _bind(p)
    except (KernelUnavailable, OSError) as e:
        print(f"dragnet C kernel unavailable (the numpy path will be used): {e}", file=sys.stderr)
        return 1
    print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
