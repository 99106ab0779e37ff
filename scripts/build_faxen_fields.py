"""Rebuild the shipped skeleton-flow fields of dragnet.faxen (one Stokes solve per packing).

.venv/bin/python scripts/build_faxen_fields.py [--packing SC BCC FCC] [--n 41]
    [--resolution production] [--out dragnet/faxen/data]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    from dragnet.faxen import FIELD_DIR, compute_skeleton_field

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--packing", nargs="+", default=["SC", "BCC", "FCC"])
    ap.add_argument("--n", type=int, default=41, help="grid nodes per direction (default 41)")
    ap.add_argument("--resolution", default="production")
    ap.add_argument("--out", type=Path, default=FIELD_DIR)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for p in args.packing:
        f = compute_skeleton_field(p, args.resolution, n=args.n)
        f.save(args.out / f"{f.packing}.npz")
        prov = {k: f.provenance[k] for k in ("n_cells", "n_dofs", "balance_error", "wall_time_s")}
        print(f.packing, json.dumps(prov), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
