"""``python -m dragnet`` runs the command line (same as the ``dragnet`` script)."""

import sys

from dragnet.cli import main

if __name__ == "__main__":
    sys.exit(main())
