"""Two convergence studies of the same cases: do their extrapolated drags agree?

    .venv/bin/python benchmarks/compare_extrapolations.py --new DIR [DIR ...] --old DIR [DIR ...]

Reads the studies stored by ``benchmarks/convergence_study.py`` (later folders override cases
of the same name) and prints, per case of ``--new``, a Markdown row: the 1x level's drag of
the new study, its extrapolation, the old study's extrapolation, their difference, and the
new 1x drag against the old extrapolation. Two studies of different base settings that
extrapolate to the same drag support both estimates; a gap larger than their estimated
errors shows an error that geometrically similar levels miss.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from convergence_study import analyse, load_studies  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--new", nargs="+", type=Path, required=True, help="study folders")
    ap.add_argument("--old", nargs="+", type=Path, required=True, help="study folders")
    args = ap.parse_args(argv)
    new, old = load_studies(args.new), load_studies(args.old)
    print(
        "| case | new 1x drag | new extrapolation | old extrapolation | difference "
        "| new 1x vs old extrapolation |"
    )
    print("|---|---|---|---|---|---|")
    for name in sorted(new):
        if name not in old:
            print(f"| {name} | (not in the old study) | | | | |")
            continue
        a, b = analyse(new[name]), analyse(old[name])
        one = next((x for x in a.levels if abs(x.scale - 1) < 1e-9), None)
        drag = f"{one.drag:.5e}" if one else "-"
        vs = f"{100 * (one.drag / b.extrapolated - 1):+.2f} %" if one else "-"
        diff = 100 * (a.extrapolated / b.extrapolated - 1)
        print(
            f"| {name} | {drag} | {a.extrapolated:.5e} | {b.extrapolated:.5e} | {diff:+.2f} % "
            f"| {vs} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
