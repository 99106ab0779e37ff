"""The compiled box-sum kernel of dragnet.dem_hook: agreement with numpy, build, fallback."""

import logging
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from dragnet.dem_hook import _ckernel, bounding_volumes, predict_drag
from dragnet.dem_hook._features import _box_sums

needs_cc = pytest.mark.skipif(_ckernel._compiler() is None, reason="no C compiler")


def sums(monkeypatch, kernel, x, r, large, idx, side, R=None):
    monkeypatch.setenv("DRAGNET_KERNEL", kernel)
    R = np.eye(3) if R is None else R
    return _box_sums(x, r, large, np.asarray(idx, dtype=np.intp), np.asarray(side), R, True)


def assert_agree(a, b, r):
    """rtol 1e-12, plus an atol of 1e-14 of the largest sphere (measures that should be 0)."""
    assert a.shape == b.shape
    if a.size == 0:
        return
    rm = float(np.max(r))
    scale = 4.0 * np.pi * np.array([rm**3, rm**2, rm**3, rm**3, rm**2])[:, None]
    err = np.abs(a - b) / (1e-12 * np.abs(a) + 1e-14 * scale)
    assert np.max(err) <= 1.0, (np.unravel_index(np.argmax(err), err.shape), np.max(err))


@pytest.fixture
def fresh_kernel():
    _ckernel._reset()
    yield
    _ckernel._reset()


@needs_cc
@pytest.mark.parametrize("seed", range(12))
def test_c_matches_numpy_on_random_assemblies(monkeypatch, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 600))
    x = rng.uniform(-1.0, 1.0, (n, 3)) * rng.uniform(0.1, 10.0)
    scale = np.ptp(x, axis=0).max()
    r = rng.uniform(0.002, 0.25, n) * scale
    if seed % 3 == 0:  # quantised: coincident centres, tangent spheres and faces
        q = scale / 8
        x = np.round(x / q) * q
        r = np.round(r / (q / 2)) * (q / 2) + q / 2
    large = r > np.quantile(r, 0.7)
    m = int(rng.integers(1, 80))
    idx = rng.integers(0, n, m)
    # boxes from much smaller than the spheres (general inclusion-exclusion) to wider
    side = rng.uniform(0.02, 1.2, m) * scale
    if seed % 3 == 0:
        side = np.round(side / q) * q + q
    a = sums(monkeypatch, "numpy", x, r, large, idx, side)
    b = sums(monkeypatch, "c", x, r, large, idx, side)
    assert_agree(a, b, r)


@needs_cc
def test_c_matches_numpy_dense_fines_and_assembly_edges(monkeypatch):
    # many fines per box (the cell grid's inner prefix sums) and boxes on the assembly's edge
    rng = np.random.default_rng(7)
    coarse = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5
    fines = rng.uniform(0.0, 3.0, (6000, 3))
    x = np.vstack([coarse, fines]) * 3e-3
    r = np.r_[np.full(len(coarse), 1.5e-3), rng.uniform(0.1e-3, 0.15e-3, len(fines))]
    large = r > 1e-3
    idx = np.r_[np.arange(len(coarse)), len(coarse) + rng.choice(len(fines), 400)]
    side = np.full(len(idx), 6e-3)
    a = sums(monkeypatch, "numpy", x, r, large, idx, side)
    b = sums(monkeypatch, "c", x, r, large, idx, side)
    assert_agree(a, b, r)
    # a rotated frame (one for all boxes) goes through the kernel too
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    assert_agree(
        sums(monkeypatch, "numpy", x, r, large, idx, side, R),
        sums(monkeypatch, "c", x, r, large, idx, side, R),
        r,
    )


@needs_cc
def test_c_tangent_and_degenerate_cases(monkeypatch):
    h = 1.0
    # spheres touching a face, an edge, a corner from inside and outside; centred on faces,
    # edges and corners; one larger than the box around the centre
    x = np.array(
        [
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [1.5, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [1.0, 1.0, 1.0],
            [1.25, 1.25, 1.25],
            [0.75, 0.75, 0.75],
            [1.0, 0.3, -0.2],
            [2.0, 0.0, 0.0],
        ]
    )
    r = np.array([3.0, 0.5, 0.5, 0.25, 0.25, 0.25, 0.25, 0.4, 1.0])
    large = r >= 1.0
    idx = np.arange(len(x))
    for side in (2 * h, 0.5, 6.0, 1.0):
        s = np.full(len(idx), side)
        assert_agree(
            sums(monkeypatch, "numpy", x, r, large, idx, s),
            sums(monkeypatch, "c", x, r, large, idx, s),
            r,
        )


@needs_cc
def test_c_empty_inputs_and_single_particle(monkeypatch):
    x = np.array([[0.1, 0.2, 0.3]])
    r = np.array([0.05])
    for large in (np.array([True]), np.array([False])):
        for side in (0.2, 0.05, 0.01):
            assert_agree(
                sums(monkeypatch, "numpy", x, r, large, [0], [side]),
                sums(monkeypatch, "c", x, r, large, [0], [side]),
                r,
            )
    out = sums(monkeypatch, "c", x, r, np.array([True]), [], [])
    assert out.shape == (5, 0)
    # all particles small or all large (one group only)
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, (50, 3))
    r = rng.uniform(0.01, 0.1, 50)
    for large in (np.zeros(50, bool), np.ones(50, bool)):
        assert_agree(
            sums(monkeypatch, "numpy", x, r, large, np.arange(50), np.full(50, 0.3)),
            sums(monkeypatch, "c", x, r, large, np.arange(50), np.full(50, 0.3)),
            r,
        )


@needs_cc
def test_distant_particles_are_summed_in_separate_groups(monkeypatch):
    """Particles far from the packing: the kernel splits at the gaps, values unchanged."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_predict import assembly

    x, r = assembly(3000)
    large = r > 0.5 * r.max()
    side = np.full(len(x), 2.0 * r.max())
    idx = np.arange(len(x))
    ref = sums(monkeypatch, "c", x, r, large, idx, side)
    far = np.array([[1.0, 1.0, 1.0], [500.0, 300.0, 0.0], [500.0, 300.0, 1e-3 * r.max()]])
    x2 = np.vstack([x, far])
    r2 = np.r_[r, r.min(), r.min(), r.max()]  # the last two overlap: one group of two
    large2 = np.r_[large, False, False, True]
    side2 = np.r_[side, np.full(3, 2.0 * r.max())]
    groups = _ckernel._independent_groups(
        x2, r2, large2.astype(np.uint8), np.arange(len(x2)), 0.5 * side2
    )
    assert groups is not None and sorted(len(g) for g in groups)[-3:-1] == [1, 2]
    assert sum(len(g) for g in groups) == len(x2)
    c = sums(monkeypatch, "c", x2, r2, large2, np.arange(len(x2)), side2)
    n = sums(monkeypatch, "numpy", x2, r2, large2, np.arange(len(x2)), side2)
    assert_agree(c, n, r2)
    assert_agree(c[:, : len(x)], ref, r)
    # the overlapping far pair sees each other: solid volume above its own sphere's
    assert c[0, -2] > c[3, -2] and c[0, -3] == c[3, -3]


@needs_cc
def test_predict_drag_same_with_both_kernels(monkeypatch):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_predict import assembly, bench_model

    model, _ = bench_model()
    x, r = assembly(3000)
    g = (0.0, -100.0, 0.0)
    monkeypatch.setenv("DRAGNET_KERNEL", "numpy")
    f0 = predict_drag(x, r, g, model=model, out_of_range="clip")
    b0 = bounding_volumes(x, r, (0.0, 1.0, 0.0))
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    f1 = predict_drag(x, r, g, model=model, out_of_range="clip")
    b1 = bounding_volumes(x, r, (0.0, 1.0, 0.0))
    np.testing.assert_allclose(f1, f0, rtol=1e-9, atol=1e-12 * np.abs(f0).max())
    for k in ("solid_volume", "solid_area", "skeleton_volume", "own_volume", "own_area"):
        np.testing.assert_allclose(getattr(b1, k), getattr(b0, k), rtol=1e-12)


def test_numpy_mode_never_uses_the_kernel(monkeypatch, fresh_kernel):
    monkeypatch.setenv("DRAGNET_KERNEL", "numpy")

    def boom(*a, **k):
        raise AssertionError("the C kernel was used")

    monkeypatch.setattr(_ckernel, "build", boom)
    monkeypatch.setattr(_ckernel, "box_sums", boom)
    assert _ckernel.load() is None
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (40, 3))
    r = rng.uniform(0.01, 0.1, 40)
    bv = bounding_volumes(x, r, small=r < 0.05)
    assert np.all(bv.solid_volume > 0)


def test_bad_kernel_mode(monkeypatch, fresh_kernel):
    monkeypatch.setenv("DRAGNET_KERNEL", "fortran")
    with pytest.raises(ValueError, match="DRAGNET_KERNEL"):
        _ckernel.load()


def _isolate(monkeypatch, tmp_path, package_writable: bool):
    """Point the package dir and the user cache into tmp_path.

    A non-writable package dir is a path below a regular file (not writable even for root).
    """
    if package_writable:
        pkg = tmp_path / "pkg"
        pkg.mkdir()
    else:
        (tmp_path / "file").write_text("")
        pkg = tmp_path / "file" / "pkg"
    cache = tmp_path / "cache"
    monkeypatch.setattr(_ckernel, "_package_dir", lambda: pkg)
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    return pkg, cache / "dragnet"


@needs_cc
def test_builds_into_user_cache_when_package_dir_is_read_only(monkeypatch, tmp_path, fresh_kernel):
    pkg, cache = _isolate(monkeypatch, tmp_path, package_writable=False)
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    lib = _ckernel.load()
    assert lib is not None
    p = _ckernel.library_path()
    assert p.parent == cache and p.name.startswith("_kernel-") and p.suffix == ".so"
    assert not pkg.exists()
    assert not [q for q in cache.iterdir() if q.name.endswith(".tmp")]  # temp file renamed
    # found again without compiling
    monkeypatch.setattr(_ckernel, "_compiler", lambda: None)
    assert _ckernel.build() == p
    # and used: same sums as numpy
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1, (60, 3))
    r = rng.uniform(0.01, 0.1, 60)
    large = r > 0.07
    assert_agree(
        sums(monkeypatch, "numpy", x, r, large, np.arange(60), np.full(60, 0.3)),
        sums(monkeypatch, "c", x, r, large, np.arange(60), np.full(60, 0.3)),
        r,
    )


@needs_cc
def test_builds_into_package_dir_when_writable_and_name_tracks_source(
    monkeypatch, tmp_path, fresh_kernel
):
    pkg, cache = _isolate(monkeypatch, tmp_path, package_writable=True)
    p = _ckernel.build()
    assert p.parent == pkg and not cache.exists()
    # an edited source gets a new name (the old library is never loaded for it)
    src = tmp_path / "_kernel.c"
    src.write_text(_ckernel.SOURCE.read_text() + "\n/* edited */\n")
    monkeypatch.setattr(_ckernel, "SOURCE", src)
    assert _ckernel.library_path() is None
    p2 = _ckernel.build()
    assert p2 != p and p2.is_file()
    assert not p.exists()  # the library of the old source is removed from the package dir


@needs_cc
def test_concurrent_builds_do_not_break(monkeypatch, tmp_path, fresh_kernel):
    pkg, _ = _isolate(monkeypatch, tmp_path, package_writable=True)
    paths, errors = [], []

    def work():
        try:
            paths.append(_ckernel.build(force=True))
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(set(paths)) == 1
    assert _ckernel._bind(paths[0]).dn_abi() == _ckernel._ABI
    assert [q.name for q in pkg.iterdir()] == [paths[0].name]


def test_no_compiler_warns_once_and_falls_back(monkeypatch, tmp_path, fresh_kernel, caplog):
    _isolate(monkeypatch, tmp_path, package_writable=True)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("DRAGNET_KERNEL", "auto")
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (40, 3))
    r = rng.uniform(0.01, 0.1, 40)
    with caplog.at_level(logging.WARNING, logger="dragnet.dem_hook._ckernel"):
        a = bounding_volumes(x, r, small=r < 0.05)
        b = bounding_volumes(x, r, small=r < 0.05)
    warned = [rec for rec in caplog.records if "numpy path" in rec.getMessage()]
    assert len(warned) == 1
    np.testing.assert_array_equal(a.solid_area, b.solid_area)
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    with pytest.raises(_ckernel.KernelUnavailable, match="unavailable"):
        _ckernel.load()


def test_failed_compilation_falls_back(monkeypatch, tmp_path, fresh_kernel, caplog):
    _isolate(monkeypatch, tmp_path, package_writable=True)
    fake = tmp_path / "fake-cc"
    fake.write_text("#!/bin/sh\necho 'fake-cc: broken' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CC", str(fake))
    monkeypatch.setenv("DRAGNET_KERNEL", "auto")
    with caplog.at_level(logging.WARNING, logger="dragnet.dem_hook._ckernel"):
        assert _ckernel.load() is None
    assert "fake-cc: broken" in caplog.text
    assert not list((tmp_path / "pkg").iterdir())  # no temp file left behind


def test_import_compiles_nothing(tmp_path):
    code = (
        "import sys, dragnet, dragnet.dem_hook\n"
        "assert 'dragnet.dem_hook._ckernel' not in sys.modules, 'kernel module imported'\n"
    )
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    assert not (tmp_path / "dragnet").exists()


@needs_cc
@pytest.mark.parametrize("seed", range(6))
def test_c_nearest_large_matches_numpy(monkeypatch, seed):
    from dragnet.dem_hook._features import _nearest_large

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 500))
    x = rng.uniform(-1.0, 1.0, (n, 3)) * rng.uniform(0.01, 100.0)
    r = rng.uniform(0.01, 0.3, n) * max(np.ptp(x), 1e-3)
    if seed % 2:  # a lattice of equal spheres: exact ties go to the lowest index
        x = np.round(x / np.ptp(x) * 4)
        r = np.full(n, 0.3)
    large = rng.uniform(size=n) < rng.uniform(0.05, 1.0)
    large[0] = True
    q = np.r_[rng.integers(0, n, 100), np.flatnonzero(large)[:5]]
    monkeypatch.setenv("DRAGNET_KERNEL", "numpy")
    a = _nearest_large(x, r, large, q)
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    b = _nearest_large(x, r, large, q)
    np.testing.assert_array_equal(a, b)
    # a query far outside the large spheres' grid
    x2 = np.vstack([x, [[1e3, -1e3, 5e2]]])
    r2 = np.r_[r, 0.01]
    l2 = np.r_[large, False]
    monkeypatch.setenv("DRAGNET_KERNEL", "numpy")
    a = _nearest_large(x2, r2, l2, np.array([n]))
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    np.testing.assert_array_equal(_nearest_large(x2, r2, l2, np.array([n])), a)


@needs_cc
@pytest.mark.parametrize("frac", [1.0, 0.5])
def test_c_pair_symmetry_equal_spheres_and_boxes(monkeypatch, frac):
    # equal spheres centred in equal boxes: each cut pair is computed once for both boxes
    rng = np.random.default_rng(11)
    g = np.arange(6) * 1.02
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = x + rng.uniform(-0.02, 0.02, x.shape)
    fines = rng.uniform(0, 5, (300, 3))
    x = np.vstack([x, fines])
    r = np.r_[np.full(216, 0.5), np.full(300, 0.05)]
    large = r > 0.1
    idx = np.flatnonzero(rng.uniform(size=len(x)) < frac)
    side = np.where(large[idx], 2.0, 1.5)  # two box sizes: only equal ones pair up
    assert_agree(
        sums(monkeypatch, "numpy", x, r, large, idx, side),
        sums(monkeypatch, "c", x, r, large, idx, side),
        r,
    )


def test_zero_gradient_particles_keep_the_single_frame(monkeypatch):
    # a seepage column: gradient along -z of varying size, zero for particles outside it
    from dragnet.dem_hook import _features

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_predict import assembly, bench_model

    model, _ = bench_model()
    x, r = assembly(2000)
    rng = np.random.default_rng(5)
    g = np.zeros((len(x), 3))
    g[:, 2] = -rng.uniform(50.0, 150.0, len(x))
    out = x[:, 2] < np.quantile(x[:, 2], 0.1)
    g0 = g.copy()
    g0[out] = 0.0
    ref = predict_drag(x, r, g, model=model, out_of_range="clip")

    def no_rotated_boxes(*a, **k):
        raise AssertionError("per-particle frames used")

    monkeypatch.setattr(_features, "_pairs", no_rotated_boxes)
    f = predict_drag(x, r, g0, model=model, out_of_range="clip")
    assert np.all(f[out] == 0.0)
    np.testing.assert_allclose(f[~out], ref[~out], rtol=1e-12, atol=0)


@needs_cc
@pytest.mark.parametrize("equal", [False, True])
def test_threads_agree_with_one_thread_and_numpy(monkeypatch, equal):
    # enough boxes for several threads; equal radii and box sides exercise the pair symmetry
    # (a cut pair computed once for both boxes), whose boxes often fall in different threads
    rng = np.random.default_rng(7)
    n = 6000
    x = rng.uniform(0.0, 1.0, (n, 3))
    r = np.full(n, 0.02) if equal else rng.uniform(0.005, 0.03, n)
    r[:300] = 0.06
    large = np.zeros(n, dtype=bool)
    large[:300] = True
    idx = np.arange(300, n)
    side = np.full(len(idx), 0.15)
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    lib = _ckernel.load()
    one = _ckernel.box_sums(lib, x, r, large, idx, 0.5 * side, 1)
    for t in (2, 3, 8):
        many = _ckernel.box_sums(lib, x, r, large, idx, 0.5 * side, t)
        np.testing.assert_allclose(many, one, rtol=1e-13, atol=1e-13 * float(one.max()))
        again = _ckernel.box_sums(lib, x, r, large, idx, 0.5 * side, t)
        np.testing.assert_array_equal(again, many)  # independent of scheduling
    assert_agree(one, sums(monkeypatch, "numpy", x, r, large, idx, side), r)
    li = np.flatnonzero(large)
    near = [_ckernel.nearest_large(lib, x, r, li, idx, 1e-12, t) for t in (1, 2, 5)]
    assert all(np.array_equal(near[0], b) for b in near[1:])


def test_thread_count_validation(monkeypatch):
    monkeypatch.delenv("DRAGNET_THREADS", raising=False)
    assert 1 <= _ckernel.threads() <= 8
    assert _ckernel.threads(3) == 3 and _ckernel.threads(np.int64(2)) == 2
    monkeypatch.setenv("DRAGNET_THREADS", "4")
    assert _ckernel.threads() == 4 and _ckernel.threads(1) == 1
    for bad in ("0", "two", "1.5"):
        monkeypatch.setenv("DRAGNET_THREADS", bad)
        with pytest.raises(ValueError, match="DRAGNET_THREADS"):
            _ckernel.threads()
    monkeypatch.delenv("DRAGNET_THREADS")
    x, r = np.array([[0.0, 0, 0], [0.01, 0, 0]]), np.array([0.004, 0.001])
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads="):
            predict_drag(x, r, (0, -1.0, 0), threads=bad)
        with pytest.raises(ValueError, match="threads="):
            bounding_volumes(x, r, threads=bad)


def _cpu_flags() -> set:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


@needs_cc
def test_vector_clones_compute_the_same_values_as_scalar_code(tmp_path):
    # the cut spheres' terms and pieces run in loops with AVX2 / AVX-512 clones picked at load
    # time: truly scalar code (no clones, no auto-vectorisation) and builds for each vector ISA
    # this CPU has must give the same sums bit for bit, so that results do not depend on the
    # CPU. Dense equal and unequal fines, small boxes: caps, edges, corners, pairs, wide balls.
    cc = _ckernel._compiler()
    flags = _cpu_flags()
    variants = {"scalar": ["-DDN_NO_CLONES", "-fno-tree-vectorize"]}
    if "avx2" in flags:
        variants["avx2"] = ["-DDN_NO_CLONES", "-mavx2"]
    if "avx512f" in flags:
        variants["avx512f"] = ["-DDN_NO_CLONES", "-mavx512f"]
    libs = {"default": _ckernel._bind(_ckernel.build())}
    for name, extra in variants.items():
        so = tmp_path / f"{name}.so"
        cmd = [*cc, *_ckernel.CFLAGS, *extra, "-o", str(so), str(_ckernel.SOURCE), *_ckernel.LIBS]
        subprocess.run(cmd, check=True, capture_output=True)
        libs[name] = _ckernel._bind(so)
    rng = np.random.default_rng(11)
    for equal in (False, True):
        n = 4000
        x = rng.uniform(0.0, 1.0, (n, 3))
        r = np.full(n, 0.02) if equal else rng.uniform(0.003, 0.04, n)
        r[:200] = 0.07
        large = np.zeros(n, dtype=bool)
        large[:200] = True
        idx = np.arange(n)
        # half-sides from below a fine's radius (wide balls) to several large radii
        half = np.where(large, 0.07, rng.choice([0.002, 0.05, 0.08], n))
        if equal:
            half[200:] = 0.05
        sums = {k: _ckernel.box_sums(lib, x, r, large, idx, half, 1) for k, lib in libs.items()}
        for k, v in sums.items():
            np.testing.assert_array_equal(v, sums["scalar"], err_msg=k)
        # not vacuous: most boxes hold surface (a box inside its own sphere holds none)
        assert np.mean(sums["scalar"][1] > 0) > 0.6


@needs_cc
def test_concurrent_calls_and_released_scratch_memory_give_the_same_sums(monkeypatch):
    # the kernel keeps its scratch memory for the next call; a call that finds it in use
    # (another Python thread) works in memory of its own: same results either way
    monkeypatch.setenv("DRAGNET_KERNEL", "c")
    lib = _ckernel.load()
    rng = np.random.default_rng(5)
    x = rng.uniform(0.0, 1.0, (5000, 3))
    r = rng.uniform(0.005, 0.03, 5000)
    r[:200] = 0.08
    large = np.arange(5000) < 200
    idx = np.arange(200, 5000)
    half = np.full(len(idx), 0.08)
    ref = _ckernel.box_sums(lib, x, r, large, idx, half, 1)
    li = np.flatnonzero(large)
    near = _ckernel.nearest_large(lib, x, r, li, idx, 1e-12, 1)
    out, errors = {}, []

    def work(k):
        try:
            out[k] = (
                _ckernel.box_sums(lib, x, r, large, idx, half, 1),
                _ckernel.nearest_large(lib, x, r, li, idx, 1e-12, 1),
            )
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    ts = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    # a thread's exception is only a warning to pytest: every thread must have delivered
    assert not errors and sorted(out) == [0, 1, 2, 3]
    for a, b in out.values():
        np.testing.assert_array_equal(a, ref)
        np.testing.assert_array_equal(b, near)
    _ckernel.release()
    np.testing.assert_array_equal(_ckernel.box_sums(lib, x, r, large, idx, half, 1), ref)
    # a much larger call grows the kept memory (new blocks, merged into one when it returns);
    # the smaller call then runs in that used memory
    xb = rng.uniform(0.0, 3.0, (60000, 3))
    rb = rng.uniform(0.005, 0.03, 60000)
    lb = np.arange(60000) < 2000
    ib = np.arange(2000, 60000)
    _ckernel.box_sums(lib, xb, rb, lb, ib, np.full(len(ib), 0.08), 2)
    np.testing.assert_array_equal(_ckernel.box_sums(lib, x, r, large, idx, half, 1), ref)
    np.testing.assert_array_equal(_ckernel.nearest_large(lib, x, r, li, idx, 1e-12, 1), near)
