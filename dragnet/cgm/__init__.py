"""Coarse-grid drag: CGM-V and CGM-S weights, Darcy drag and Kozeny–Carman conductivity."""

from ._formulas import (
    GAMMA_W,
    MU_WATER,
    RHO_W,
    G,
    cgm_s_drag,
    cgm_s_share,
    cgm_v_drag,
    cgm_v_share,
    darcy_total_drag,
    darcy_velocity,
    kozeny_carman_conductivity,
    permeability_from_conductivity,
    specific_surface,
    specific_surface_binary,
)

__all__ = [
    "G",
    "GAMMA_W",
    "MU_WATER",
    "RHO_W",
    "cgm_s_drag",
    "cgm_s_share",
    "cgm_v_drag",
    "cgm_v_share",
    "darcy_total_drag",
    "darcy_velocity",
    "kozeny_carman_conductivity",
    "permeability_from_conductivity",
    "specific_surface",
    "specific_surface_binary",
]
