"""The study's Table 5.1 grid of small-sphere sizes and positions, as an enumerator."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._cell import CellParams, SmallSphere, UnitCell, _check_packing

__all__ = ["GridCase", "TABLE51", "grid_axes", "table51_cases", "table51_counts"]

# start : step : stop (stop included), as multiples of L where the study wrote them so (Table 5.1).
_L = 0.01
TABLE51 = {
    "SC": {
        "d": (0.0001, _L / 100, 0.0036),
        "x": (_L / 2, _L / 20, 3 * _L / 4),
        "y": (_L / 4, _L / 20, 3 * _L / 4),
        "z": (_L / 2, _L / 20, 3 * _L / 4),
    },
    "BCC": {
        "d": (0.0001, _L / 100, 0.0016),
        "x": (0.001, _L / 10, _L / 2),
        "y": (0.001, _L / 10, _L),
        "z": (0.001, _L / 10, _L / 2),
    },
    "FCC": {
        "d": (0.0001, _L / 100, 0.0011),
        "x": (0.001, _L / 10, _L / 2),
        "y": (0.001, _L / 10, _L),
        "z": (0.001, _L / 10, _L / 2),
    },
}


def _arange_inclusive(start: float, step: float, stop: float) -> np.ndarray:
    n = int(round((stop - start) / step)) + 1
    # round to 1e-12 m so that grid values are exact decimal positions, not float drift
    return np.round(start + step * np.arange(n), 12)


def grid_axes(packing: str) -> dict[str, np.ndarray]:
    """The d, x, y, z values [m] of Table 5.1 for ``packing`` (L = 0.01 m)."""
    spec = TABLE51[_check_packing(packing)]
    return {k: _arange_inclusive(*v) for k, v in spec.items()}


@dataclass(frozen=True)
class GridCase:
    """One valid Table 5.1 case.

    Attributes
    ----------
    case_id : str
        Stable identifier, e.g. ``SC-d0.0010-x0.0050-y0.0050-z0.0050``.
    packing : str
        Packing.
    d : float
        Small-sphere diameter [m].
    x, y, z : float
        Small-sphere centre [m].
    """

    case_id: str
    packing: str
    d: float
    x: float
    y: float
    z: float

    def params(self, **kw) -> CellParams:
        """Cell parameters of this case (keyword arguments override CellParams fields)."""
        return CellParams(self.packing, small=SmallSphere(self.d, (self.x, self.y, self.z)), **kw)


def case_id(packing: str, d: float, x: float, y: float, z: float) -> str:
    """Stable case identifier (0.1 µm resolution)."""
    return f"{packing}-d{d:.7f}-x{x:.7f}-y{y:.7f}-z{z:.7f}"


def table51_cases(
    packing: str | None = None,
    clearance: float = 0.0,
    face_clearance: float | None = None,
    **cell_kw,
) -> list[GridCase]:
    """Valid cases of the Table 5.1 grid.

    Parameters
    ----------
    packing : str or None
        One packing, or all three (SC, BCC, FCC) when None.
    clearance, face_clearance : float
        Placement rules of :class:`CellParams` [m]; a gap must exceed them (touching is rejected
        even at 0); ``face_clearance=None`` is ``clearance / 2``.
    **cell_kw
        Other :class:`CellParams` fields (contact treatment...). The neck envelope can reject a
        few more placements than the touching spheres alone.

    Returns
    -------
    list of GridCase
        In a stable order (packing, d, x, y, z).
    """
    L = cell_kw.get("L", 0.01)
    if L != 0.01:
        raise ValueError(
            f"L={L!r}: the Table 5.1 grid is given in metres for the study's L = 0.01 m cells"
        )
    packings = [_check_packing(packing)] if packing else ["SC", "BCC", "FCC"]
    out = []
    for p in packings:
        ax = grid_axes(p)
        skel = UnitCell(
            CellParams(p, clearance=clearance, face_clearance=face_clearance, **cell_kw)
        )
        D, X, Y, Z = np.meshgrid(ax["d"], ax["x"], ax["y"], ax["z"], indexing="ij")
        D, X, Y, Z = (a.ravel() for a in (D, X, Y, Z))
        ok = skel.valid_mask(np.stack([X, Y, Z], axis=1), D / 2)
        for d, x, y, z in zip(D[ok], X[ok], Y[ok], Z[ok], strict=True):
            out.append(GridCase(case_id(p, d, x, y, z), p, float(d), float(x), float(y), float(z)))
    return out


def table51_counts(clearance: float = 0.0, face_clearance: float | None = None, **cell_kw) -> dict:
    """Number of valid grid cases per packing and in total for a clearance [m]."""
    counts = {
        p: len(table51_cases(p, clearance, face_clearance, **cell_kw)) for p in ("SC", "BCC", "FCC")
    }
    counts["total"] = sum(counts.values())
    return counts
