#!/usr/bin/env python3
"""Generate a drag dataset: a thin wrapper of ``dragnet generate`` (same options).

Examples::

    python scripts/generate_dataset.py --grid all --out runs/table51 --workers 2 \
        --csv data/table51.csv
    mpirun -n 9 python -m mpi4py.futures scripts/generate_dataset.py --grid all \
        --out runs/table51 --executor mpi --csv data/table51.csv
"""

import sys

from dragnet.cli import main

if __name__ == "__main__":
    sys.exit(main(["generate", *sys.argv[1:]]))
