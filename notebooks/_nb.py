"""Shared helpers of the notebooks (paths, figure output); not a notebook itself."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"


def figure_dir() -> Path:
    """Where the notebooks write their PNGs: ``$DRAGNET_FIGURES`` or ``docs/figures``."""
    d = Path(os.environ.get("DRAGNET_FIGURES", ROOT / "docs" / "figures"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def load_table51():
    """The committed Table 5.1 dataset, rows with status ok."""
    import pandas as pd

    df = pd.read_csv(DATA / "table51.csv")
    return df[df["status"] == "ok"].reset_index(drop=True)
