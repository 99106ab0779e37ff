"""Rename the resolution of dataset records after their own mesh settings.

When a name of ``dragnet.unitcells.RESOLUTIONS`` moves to other settings (``production``
became ``production-v1`` when a finer ``production`` was chosen), the records of the older
datasets still carry the old name. Every record keeps the ``mesh_params`` it was computed
with; this rewrites its ``resolution`` (and the folder's ``sweep.json``) to match them, then
re-consolidates the CSV if one is given. Idempotent::

    .venv/bin/python scripts/relabel_resolutions.py data/sweeps/table51 --csv data/table51.csv
"""

from __future__ import annotations

import argparse
import json
import logging


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="dataset folders (OUT of dragnet generate)")
    ap.add_argument("--csv", nargs="*", default=[], help="CSV to rewrite, one per folder")
    args = ap.parse_args(argv)
    if args.csv and len(args.csv) != len(args.folders):
        ap.error(f"--csv names {len(args.csv)} files for {len(args.folders)} folders")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from dragnet.dataset import consolidate, relabel_resolutions

    out = {}
    for i, folder in enumerate(args.folders):
        out[folder] = relabel_resolutions(folder)
        if args.csv:
            consolidate(folder, args.csv[i])
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
