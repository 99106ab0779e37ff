"""Re-consolidate the committed dataset CSVs after a change of a derived column (``faxen``).

The ``faxen`` column is not stored in the records: consolidation computes it from the shipped
skeleton fields (:mod:`dragnet.faxen`). After those fields change
(``scripts/build_faxen_fields.py``), this rewrites every committed CSV from its sweep folder
and refuses (leaving the old file) if anything but the derived columns would change::

    .venv/bin/python scripts/refresh_derived_columns.py [--dry-run]
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
DERIVED = {"faxen"}
#: sweep folder -> the committed CSVs consolidated from it
TARGETS = {
    "table51-v3": ["table51.csv", "sweeps/table51-v3/dataset.csv"],
    "random_holdout-v3": ["random_holdout.csv", "sweeps/random_holdout-v3/dataset.csv"],
    "random_select-v3": ["random_select.csv", "sweeps/random_select-v3/dataset.csv"],
    "table51-v2": ["v2/table51.csv", "sweeps/table51-v2/dataset.csv"],
    "random_holdout-v2": ["v2/random_holdout.csv", "sweeps/random_holdout-v2/dataset.csv"],
    "random_select-v2": ["v2/random_select.csv", "sweeps/random_select-v2/dataset.csv"],
    "table51": ["v1/table51.csv"],
    "random_holdout": ["v1/random_holdout.csv"],
    "random_select": ["v1/random_select.csv"],
    "mirror-check": ["sweeps/mirror-check/dataset.csv"],
}


def _rows(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def main(argv=None) -> int:
    from dragnet.dataset import consolidate

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dry-run", action="store_true", help="check and report, write nothing")
    args = ap.parse_args(argv)
    plan = []
    with tempfile.TemporaryDirectory() as tmp:
        for folder, csvs in TARGETS.items():
            new = Path(tmp) / f"{folder}.csv"
            consolidate(DATA / "sweeps" / folder, new)
            fresh = _rows(new)
            for rel in csvs:
                old = _rows(DATA / rel)
                if [r["case_id"] for r in old] != [r["case_id"] for r in fresh]:
                    print(f"{rel}: other rows than {folder} gives; left alone", file=sys.stderr)
                    return 1
                changed = {
                    k for a, b in zip(old, fresh, strict=True) for k in a if a[k] != b.get(k)
                }
                if changed - DERIVED:
                    print(f"{rel}: {sorted(changed - DERIVED)} would change; left alone")
                    return 1
                n = sum(a["faxen"] != b["faxen"] for a, b in zip(old, fresh, strict=True))
                print(f"{rel}: {len(fresh)} rows, faxen changed in {n}")
                plan.append((new.read_bytes(), DATA / rel))
        if not args.dry_run:
            from dragnet._io import atomic_write_bytes

            for content, path in plan:
                atomic_write_bytes(path, content)
    return 0


if __name__ == "__main__":
    sys.exit(main())
