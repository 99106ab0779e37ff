"""Rename the resolution of dataset records after their own mesh settings.

When a name of ``dragnet.unitcells.RESOLUTIONS`` moves to other settings (``production``
became ``production-v1`` when a finer ``production`` was chosen), the records of the older
datasets still carry the old name. Every record keeps the ``mesh_params`` it was computed
with; this rewrites its ``resolution`` (and the folder's ``sweep.json``) to match them, then
re-consolidates the CSV if one is given. Idempotent::

    .venv/bin/python scripts/relabel_resolutions.py data/sweeps/table51 --csv data/v1/table51.csv

(``data/sweeps/table51`` holds the ``production-v1`` records, whose CSV is
``data/v1/table51.csv``.) An existing CSV is rewritten only if nothing but its
``resolution`` column changes: a CSV of another dataset is refused (``--force`` overrides).
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", help="dataset folders (OUT of dragnet generate)")
    ap.add_argument("--csv", nargs="*", default=[], help="CSV to rewrite, one per folder")
    ap.add_argument(
        "--force", action="store_true", help="rewrite a CSV even if more than resolution changes"
    )
    args = ap.parse_args(argv)
    if args.csv and len(args.csv) != len(args.folders):
        ap.error(f"--csv names {len(args.csv)} files for {len(args.folders)} folders")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from dragnet.dataset import consolidate, relabel_resolutions

    out = {}
    for i, folder in enumerate(args.folders):
        out[folder] = relabel_resolutions(folder)
        if args.csv:
            _consolidate_checked(folder, Path(args.csv[i]), args.force, consolidate)
    print(json.dumps(out, indent=1))
    return 0


def _consolidate_checked(folder, csv_path: Path, force: bool, consolidate) -> None:
    """Consolidate into ``csv_path``, refusing to replace another dataset's CSV."""
    import tempfile

    from dragnet.dataset import read_dataset_csv

    if not csv_path.is_file() or force:
        consolidate(folder, csv_path)
        return
    with tempfile.TemporaryDirectory(dir=csv_path.parent) as tmp:
        new = Path(tmp) / csv_path.name
        consolidate(folder, new)

        def rows(p):
            return {
                r["case_id"]: {k: v for k, v in r.items() if k != "resolution"}
                for r in read_dataset_csv(p)
            }

        old_rows, new_rows = rows(csv_path), rows(new)
        if old_rows != new_rows:
            diff = sorted(set(old_rows) ^ set(new_rows)) or [
                c for c in old_rows if old_rows[c] != new_rows[c]
            ]
            raise SystemExit(
                f"{csv_path} is not the CSV of {folder}: more than its resolution column would "
                f"change ({len(diff)} case(s), first {diff[0]}); pass --force to rewrite it"
            )
        new.replace(csv_path)


if __name__ == "__main__":
    raise SystemExit(main())
