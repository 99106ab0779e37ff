"""``dragnet generate``: a resumable, fault-tolerant sweep of Stokes solves into a dataset."""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import sys
from pathlib import Path

from dragnet.unitcells import RESOLUTIONS

from ._common import add_command, is_root, print_json, stdout_to_stderr

__all__ = ["register", "run"]

log = logging.getLogger(__name__)

#: Exit code when another sweep holds the dataset's lock.
EXIT_LOCKED = 3
#: Exit code when the sweep finished but some of its cases are recorded as failed.
EXIT_INCOMPLETE = 1


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``generate`` subcommand."""
    p = add_command(
        subparsers,
        "generate",
        run,
        help="solve many cells into a dataset (resumable; local or MPI workers)",
        description=(
            "Solve Stokes flow for many small-sphere placements and write one checksummed "
            "record per case into OUT/records/. Re-running the same command skips the finished "
            "cases and recomputes missing or corrupt ones; failed cases are recorded with "
            "their error (re-run them with --retry-failed). Exit code 0: every case is ok; 1: "
            "some cases failed; 2: bad input; 3: another sweep holds OUT. MPI: 'mpirun -n K "
            "python -m mpi4py.futures -m dragnet generate ... --executor mpi' (K-1 workers)."
        ),
    )
    src = p.add_argument_group("cases (one of)")
    one = src.add_mutually_exclusive_group()
    one.add_argument(
        "--grid",
        choices=("SC", "BCC", "FCC", "all"),
        help="the valid Table 5.1 grid cases of one packing or all three",
    )
    one.add_argument(
        "--random",
        type=int,
        metavar="N",
        help="N random valid cases of --packing (uniform within its Table 5.1 "
        "ranges, seeded by --seed)",
    )
    one.add_argument(
        "--cases",
        metavar="FILE.csv",
        help="cases from a CSV with columns packing,d,x,y,z [m] (case_id optional)",
    )
    one.add_argument(
        "--consolidate-only",
        action="store_true",
        help="solve nothing: write the CSV (--csv, default OUT/dataset.csv) from "
        "the records of OUT",
    )
    src.add_argument(
        "--packing",
        choices=("SC", "BCC", "FCC", "all"),
        help="packing of --random; 'all' splits N evenly over SC, BCC and FCC "
        "(seeds SEED, SEED+1, SEED+2)",
    )
    src.add_argument("--seed", type=int, default=0, help="seed of --random")
    src.add_argument(
        "--shuffle",
        action="store_true",
        help="run the cases in a seeded random order (--seed), so that a partial sweep "
        "covers the whole range; records and results do not depend on the order",
    )
    src.add_argument("--limit", type=int, metavar="N", help="only the first N cases (demos, tests)")
    g = p.add_argument_group("sweep")
    g.add_argument("--out", required=True, metavar="DIR", help="dataset folder")
    g.add_argument(
        "--resolution", choices=tuple(RESOLUTIONS), default="production", help="mesh resolution"
    )
    g.add_argument(
        "--clearance",
        type=float,
        default=2e-5,
        help="smallest gap [m] between the small sphere and a large one",
    )
    g.add_argument(
        "--mode",
        choices=("cell", "periodic"),
        default="cell",
        help="boundary conditions (see 'dragnet solve --help')",
    )
    g.add_argument(
        "--symmetry",
        action="store_true",
        help="solve a cell whose small sphere is centred on x = L/2 or z = L/2 on the part "
        "those mirror planes leave (the same case: 2.2-2.4 times faster, "
        "benchmarks/results/mirror_vs_whole.txt; the "
        "record's 'mirror' says what was used, and a re-run counts records solved either way "
        "as done); cell mode only",
    )
    g.add_argument(
        "--reflect",
        action="store_true",
        help="solve one cell of each group of cases that a symmetry of the problem maps onto "
        "each other (the x <-> z swap; the mirror image in y = L/2 with the flow reversed) "
        "and write the others' records as its images, the transverse forces mapped (columns "
        "reflected_from, reflection; up to four cases per solve, see data/README.md); a "
        "re-run counts solved and imaged records alike; cell mode only",
    )
    g.add_argument("--workers", type=int, default=1, help="worker processes of the local executor")
    g.add_argument(
        "--executor",
        choices=("local", "mpi"),
        default="local",
        help="local: process pool on this machine; mpi: the worker ranks of "
        "'mpirun -n K python -m mpi4py.futures -m dragnet generate ...'",
    )
    g.add_argument(
        "--retry-failed", action="store_true", help="re-run the cases recorded as failed"
    )
    g.add_argument(
        "--status",
        action="store_true",
        help="solve nothing: report how many cases of the sweep have an ok or failed record "
        "at these settings, how many a run would solve and roughly how long it would take by "
        "the records' times (with --symmetry: a run using the mirror planes) (exit 0 when "
        "complete, 1 when not)",
    )
    g.add_argument(
        "--csv",
        metavar="PATH",
        help="consolidate all valid records of OUT into this CSV at the end",
    )
    g.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar (default: shown when stderr is a terminal)",
    )
    g.add_argument(
        "--progress", action="store_true", help="progress bar even when stderr is not a terminal"
    )
    g.add_argument(
        "--json", action="store_true", help="print the summary as one JSON object on stdout only"
    )
    return p


def _cases(args):
    from dragnet.dataset import grid_cases, random_cases, read_cases_csv

    if args.grid:
        cases = grid_cases(args.grid, clearance=args.clearance)
    elif args.random is not None:
        if not args.packing:
            raise ValueError("--random needs --packing SC|BCC|FCC|all")
        if args.packing == "all":
            cases = []
            for i, pk in enumerate(("SC", "BCC", "FCC")):
                n_i = args.random // 3 + (1 if i < args.random % 3 else 0)
                cases += random_cases(n_i, pk, seed=args.seed + i, clearance=args.clearance)
        else:
            cases = random_cases(
                args.random, args.packing, seed=args.seed, clearance=args.clearance
            )
    elif args.cases:
        from dragnet.unitcells import UnitCell

        cases = read_cases_csv(args.cases)
        # say so now, not only as failed records after the run (the sweep records them so)
        bad = []
        for c in cases:
            try:
                UnitCell(c.params(clearance=args.clearance))
            except ValueError as err:
                bad.append(f"{c.case_id}: {err}")
        if bad and is_root():
            print(
                f"dragnet generate: warning: --cases={str(args.cases)!r}: {len(bad)} of "
                f"{len(cases)} placements are not valid at --clearance={args.clearance} m and "
                f"will be recorded as failed, e.g. {bad[0]}",
                file=sys.stderr,
                flush=True,
            )
    else:
        raise ValueError(
            "give the cases: --grid, --random N --packing P, --cases FILE.csv "
            "(or --consolidate-only)"
        )
    if args.shuffle:
        import numpy as np

        order = np.random.default_rng(args.seed).permutation(len(cases))
        cases = [cases[i] for i in order]
    if args.limit is not None:
        if args.limit < 0:
            raise ValueError(f"--limit={args.limit} must be >= 0")
        cases = cases[: args.limit]
    return cases


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM stops a sweep as Ctrl-C does (workers stopped, records kept, exit 130).

    A sweep started in the background by a script (``nohup ... &``) ignores SIGINT, so
    ``kill PID`` (SIGTERM) is how it is stopped; without this the workers would be left
    running their cases.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _check_args(args) -> None:
    """Conflicting options and unusable paths, before anything is read or solved."""
    if not (math.isfinite(args.clearance) and args.clearance >= 0):
        # before the cases are built: else every placement is reported invalid first
        raise ValueError(f"--clearance={args.clearance} must be a finite number >= 0 m")
    if args.consolidate_only and args.status:
        raise ValueError(
            "--status and --consolidate-only exclude each other (--status writes "
            "nothing, --consolidate-only writes the CSV)"
        )
    for opt in ("symmetry", "reflect"):
        if getattr(args, opt) and args.consolidate_only:
            raise ValueError(
                f"--{opt} chooses how cases are solved: it does nothing with "
                "--consolidate-only (records made either way count alike)"
            )
    if args.consolidate_only:
        ignored = [
            opt
            for opt, given in (
                ("--limit", args.limit is not None),
                ("--shuffle", args.shuffle),
                ("--retry-failed", args.retry_failed),
            )
            if given
        ]
        if ignored:
            raise ValueError(
                f"{', '.join(ignored)} choose which cases are solved: nothing with "
                "--consolidate-only, which writes every record of --out that stands"
            )
    if args.packing and args.random is None:
        raise ValueError(f"--packing={args.packing} applies to --random only")
    if args.progress and args.no_progress:
        raise ValueError("--progress and --no-progress exclude each other")
    if not 0 <= args.seed < 2**32:
        raise ValueError(f"--seed={args.seed} must be in [0, 2**32)")
    if args.random is not None and args.random < 0:
        raise ValueError(f"--random={args.random} must be >= 0")
    if args.cases and not Path(args.cases).is_file():
        raise ValueError(f"--cases={args.cases!r}: no such file")
    if args.csv and Path(args.csv).is_dir():
        raise ValueError(f"--csv={args.csv!r} is a directory; give the CSV file's path")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ValueError(f"--out={args.out!r} exists and is not a directory")


def run(args: argparse.Namespace) -> int:
    """Run ``dragnet generate``."""
    from dragnet.dataset import Sweep, SweepLocked, consolidate

    _check_args(args)
    if args.consolidate_only:
        res = consolidate(args.out, args.csv)
        if args.json:
            print_json(res.to_dict())
        else:
            print(
                f"{res.csv}: {res.rows} rows ({res.ok} ok, {res.failed} failed), "
                f"{len(res.invalid)} invalid record files skipped, {len(res.stale)} records "
                "left out that a sweep of the folder would recompute"
            )
        return 0
    if args.workers < 1:
        raise ValueError(f"--workers={args.workers} must be >= 1")
    cases = _cases(args)
    if not cases and args.limit != 0 and getattr(args, "random", None) != 0:
        if args.cases:
            raise ValueError(f"no cases to run: --cases={args.cases!r} lists none")
        # e.g. a clearance that leaves no valid grid placement: say so, do not report "complete"
        raise ValueError(
            f"no cases to run: the selection is empty (with --clearance={args.clearance} m no "
            "placement of it is valid; the study's cases use 2e-5 m)"
        )
    progress = False if args.no_progress else (True if args.progress else None)
    sweep = Sweep(
        args.out,
        cases,
        resolution=args.resolution,
        workers=args.workers,
        clearance=args.clearance,
        mode=args.mode,
        executor=args.executor,
        retry_failed=args.retry_failed,
        progress=progress,
        stdout_to_stderr=args.json,
        symmetry=args.symmetry,
        reflect=args.reflect,
    )
    if args.status:
        st = sweep.status()
        if args.json:
            print_json(st.to_dict())
        else:
            print(st.format())
        return 0 if st.complete else EXIT_INCOMPLETE
    try:
        with stdout_to_stderr(args.json), _terminate_as_interrupt():
            summary = sweep.run()
            if args.csv:
                summary.csv = consolidate(args.out, args.csv).csv
    except SweepLocked as e:
        print(f"dragnet generate: error: {e}", file=sys.stderr)
        return EXIT_LOCKED
    if args.json:
        print_json(summary.to_dict())
    else:
        print(summary.format())
    return 0 if summary.complete else EXIT_INCOMPLETE
