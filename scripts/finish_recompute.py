"""Fold the finished ``production-next`` recompute into the committed datasets.

Run once ``scripts/recompute_production_next.sh --status`` reports every set complete and
``production`` names the recomputed settings in ``dragnet.unitcells.RESOLUTIONS`` (the
former ``production`` renamed ``production-v2``). For each of ``table51``, ``random_holdout``
and ``random_select`` it

1. checks that the v3 folder holds an ok record of every SC and BCC case of the v2 folder
   (the same seeded cases) and that these records are meshed as ``production`` meshes now;
2. copies the v2 folder's FCC records into the v3 folder (FCC is meshed alike by both
   settings: its records stand; they are copied byte for byte, checksums and all);
3. names every record of both folders after its own settings (``relabel_resolutions``: the
   v2 folder becomes ``production-v2``, the v3 folder ``production``);
4. moves ``data/<set>.csv`` to ``data/v2/<set>.csv`` and consolidates: the v2 folder into
   ``data/v2/<set>.csv``, the v3 folder into ``data/<set>.csv`` (and each folder's own
   ``dataset.csv``).

Then it names the records of every other folder under ``data/sweeps`` after their settings
too (``mirror-check`` holds ``production-v2`` records). Idempotent: a second run copies
nothing and rewrites the CSVs with the same rows. Prints a JSON summary. Afterwards: retrain
the shipped model and rerun the benchmarks that read the datasets (``data/README.md``)::

    .venv/bin/python scripts/finish_recompute.py            # --data DIR for a copy of data/
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
from pathlib import Path

SETS = ("table51", "random_holdout", "random_select")


def _ok_ids(good: dict, packings) -> set[str]:
    return {cid for cid, r in good.items() if r["status"] == "ok" and r["packing"] in packings}


def _rows_but_names(path: Path) -> dict[str, dict]:
    """A consolidated CSV's rows by case id, every column but ``resolution``."""
    import csv

    with open(path, newline="") as f:
        return {
            r["case_id"]: {k: v for k, v in r.items() if k != "resolution"}
            for r in csv.DictReader(f)
        }


def finish(data: Path, allow_partial: bool = False) -> dict:
    """Steps 1-4 of the module docstring on the datasets under ``data``; the summary.

    Refuses (``SystemExit``, before it changes any set) a v3 folder that lacks
    SC or BCC cases of v2 (unless ``allow_partial``), holds others, or holds records not meshed
    as ``production`` meshes them now; FCC records that ``production`` does not mesh alike; a
    copied record that differs from its v2 original. After consolidating, refuses CSVs that
    leave records out or miss rows, and a rebuilt ``data/v2/<set>.csv`` that differs from the
    committed one in anything but the resolution names.
    """
    from dragnet.dataset import consolidate, relabel_resolutions, scan_records
    from dragnet.dataset._sweep import _meshed_alike

    sweeps = data / "sweeps"
    summary, checked = {}, {}
    for name in SETS:
        v2, v3 = sweeps / f"{name}-v2", sweeps / f"{name}-v3"
        for folder in (v2, v3):
            if not (folder / "records").is_dir():
                raise SystemExit(f"{folder} is not a dataset folder")
        # v3 under the current names first: a recompute resumed with --resolution production
        # accepts the folder
        relabel_resolutions(v3)
        good2, bad2 = scan_records(v2)
        good3, bad3 = scan_records(v3)
        if bad2 or bad3:
            raise SystemExit(f"{name}: invalid records {sorted(bad2) + sorted(bad3)}")
        not_ok = sorted(c for c, r in {**good2, **good3}.items() if r["status"] != "ok")
        if not_ok:
            raise SystemExit(f"{name}: records not ok: {not_ok[:3]} ...")
        want = _ok_ids(good2, ("SC", "BCC"))
        have = _ok_ids(good3, ("SC", "BCC"))
        fcc = _ok_ids(good2, ("FCC",))
        missing, extra = sorted(want - have), sorted(set(good3) - want - fcc)
        if extra:
            raise SystemExit(f"{v3} holds cases the v2 set has not: {extra[:3]} ...")
        if missing and not allow_partial:
            raise SystemExit(
                f"{v3} lacks {len(missing)} of the {len(want)} SC and BCC cases "
                f"(e.g. {missing[0]}): finish scripts/recompute_production_next.sh first"
            )
        for cid in sorted(have) + sorted(fcc):
            rec = (good3 if cid in have else good2)[cid]
            if not _meshed_alike(rec, rec["packing"], "production"):
                raise SystemExit(
                    f"{name}/{cid} is not meshed as 'production' meshes {rec['packing']} now "
                    "(for SC and BCC: rename the resolutions first, dragnet/unitcells/_gmsh.py)"
                )
        checked[name] = (v2, v3, good2, good3, have, fcc, missing)
    # every set checked: now change them
    for name, (v2, v3, good2, good3, have, fcc, missing) in checked.items():
        copied = 0
        for cid in sorted(fcc):
            src = v2 / "records" / f"{cid}.json"
            dst = v3 / "records" / f"{cid}.json"
            if dst.exists():  # copied before: the same record but for its name
                skip = ("resolution", "checksum")
                a, b = ({k: v for k, v in g[cid].items() if k not in skip} for g in (good2, good3))
                if a != b:
                    raise SystemExit(f"{dst} differs from {src}")
                continue
            tmp = dst.with_suffix(".json.tmp")
            shutil.copyfile(src, tmp)
            os.replace(tmp, dst)  # a crash leaves no half-copied record
            copied += 1
        entry = {"fcc_copied": copied, "sc_bcc_missing": len(missing)}
        for tag, folder in (("v2", v2), ("v3", v3)):
            entry[f"relabel_{tag}"] = relabel_resolutions(folder)
        old_csv, kept_csv = data / f"{name}.csv", data / "v2" / f"{name}.csv"
        if old_csv.exists() and not kept_csv.exists():
            kept_csv.parent.mkdir(exist_ok=True)
            os.replace(old_csv, kept_csv)
        committed = _rows_but_names(kept_csv) if kept_csv.exists() else None
        for folder, csv, n_want in ((v2, kept_csv, len(good2)), (v3, old_csv, len(have | fcc))):
            cons = consolidate(folder, csv)
            consolidate(folder)  # the folder's own dataset.csv
            if cons.stale or cons.invalid or cons.rows != n_want:
                raise SystemExit(
                    f"{csv}: {cons.rows} rows of {n_want}; left out {dict(cons.stale)}, "
                    f"invalid {dict(cons.invalid)}"
                )
            entry[str(csv.relative_to(data))] = {
                "rows": cons.rows,
                "resolutions": sorted({r["resolution"] for r in scan_records(folder)[0].values()}),
            }
        if committed is not None and _rows_but_names(kept_csv) != committed:
            raise SystemExit(f"{kept_csv}, rebuilt from {v2}, differs from the committed one")
        summary[name] = entry
    done = {f"{n}-{v}" for n in SETS for v in ("v2", "v3")}
    for folder in sorted(p for p in sweeps.iterdir() if (p / "records").is_dir()):
        if folder.name not in done:
            summary[f"sweeps/{folder.name}"] = {"relabel": relabel_resolutions(folder)}
            if (folder / "dataset.csv").exists():
                consolidate(folder)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = Path(__file__).resolve().parent.parent
    ap.add_argument("--data", type=Path, default=root / "data", help="data folder (default: data/)")
    ap.add_argument(
        "--allow-partial",
        action="store_true",
        help="go on with SC or BCC cases missing from v3 (a trial run on a copy of data/)",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    json.dump(finish(args.data, args.allow_partial), sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
