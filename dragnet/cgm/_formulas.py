"""Coarse-grid drag formulas as small, pure, vectorised functions.

Equation numbers refer to the thesis in ``shared/seeds`` (Chapter 5 is the study, Pirnia et
al. 2019, *Transport in Porous Media*; Chapters 3–4 the coupled erosion model). SI units.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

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

G = 9.81  #: gravitational acceleration [m/s²]
RHO_W = 1000.0  #: density of water [kg/m³]
GAMMA_W = RHO_W * G  #: unit weight of water [N/m³]
MU_WATER = 1.0e-3  #: dynamic viscosity of water [Pa·s]


def _along(g: np.ndarray, scale: np.ndarray, vector: bool | None, what: str) -> np.ndarray:
    """``g × scale`` for a scalar or a vector (trailing axis of 3) field ``g``.

    ``vector=None`` infers it: ``g`` is a vector field when its last axis has length 3 and it
    has one more axis than ``scale`` (or ``scale`` is a scalar, or a list of other than 3
    particles with one vector for all). With 3 particles and 3 values it cannot tell: then
    ``vector`` must be given.
    """
    if vector is None:
        if g.ndim == 0 or g.shape[-1] != 3:
            vector = False
        elif g.ndim == scale.ndim + 1 or scale.ndim == 0:
            vector = True
        elif g.ndim == scale.ndim and scale.shape[-1] == 3:
            raise ValueError(
                f"{what} of shape {g.shape} with 3 particles: one vector for all or one "
                "scalar per particle? pass vector=True or vector=False"
            )
        else:
            vector = g.ndim == 1  # one vector for all of N != 3 particles
    if vector:
        if g.ndim == 0 or g.shape[-1] != 3:
            raise ValueError(f"vector=True needs {what} with a last axis of 3, got {g.shape}")
        return g * scale[..., None]
    return g * scale


def _shares(x: np.ndarray, axis: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if np.any(~np.isfinite(x)) or np.any(x < 0):
        raise ValueError(f"particle measures must be finite and >= 0, got min {float(np.min(x))!r}")
    total = np.sum(x, axis=axis, keepdims=True)
    if np.any(total <= 0):
        raise ValueError("the particle measures of a volume sum to zero")
    return x / total


def cgm_v_share(volumes, axis: int = -1) -> np.ndarray:
    r"""CGM-V weight of each particle: its share of the total drag by volume.

    .. math:: F_i / F_D = V_i / \sum_j V_j = V_i / ((1 - n) V)

    Eqs. 5.7–5.8 of the study: ``F_Dpi = F_D V_pi / ((1 - n) V)``; the solid volume of the REV
    ``(1 - n) V`` is the sum of the particle volumes inside it.

    Parameters
    ----------
    volumes : array_like
        Volume inside the REV of each particle [m³] (cut particles count by the part inside).
    axis : int
        Axis along which particles of one REV are listed.

    Returns
    -------
    ndarray
        Shares, summing to 1 along ``axis``.
    """
    return _shares(volumes, axis)


def cgm_s_share(areas, axis: int = -1) -> np.ndarray:
    r"""CGM-S weight of each particle: its share of the total drag by surface.

    .. math:: F_i / F_D = A_i / \sum_j A_j

    Eq. 5.10 of the study (with the particle surface for A; for spheres the projected area
    πd²/4 is proportional to it, so the shares are the same).

    Parameters
    ----------
    areas : array_like
        Surface inside the REV of each particle [m²].
    axis : int
        Axis along which particles of one REV are listed.
    """
    return _shares(areas, axis)


def cgm_v_drag(pressure_gradient, volume, porosity, *, vector: bool | None = None) -> np.ndarray:
    r"""CGM-V drag on a particle [N].

    .. math:: \mathbf F_{Dp} = \frac{-(\nabla P - \rho_w \mathbf g)}{1 - n} V_p

    Eq. 5.9 of the study, with the sign chosen so that the drag points down the gradient
    (along the flow). ``pressure_gradient`` is the driving gradient ∇P − ρ_w g [Pa/m]; for the
    unit cells, −ΔP/L along y.

    Parameters
    ----------
    pressure_gradient : array_like, (..., 3) or scalar
        Driving pressure gradient [Pa/m].
    volume : array_like
        Particle volume [m³].
    porosity : array_like
        Porosity n of the REV, in [0, 1). It broadcasts with ``volume`` by numpy's rules
        (trailing axes first): one porosity per REV for volumes of shape (M REVs, N particles)
        has shape (M, 1); a (M,) array would line up with the particles when M = N.
    vector : bool, optional
        Whether ``pressure_gradient`` is a vector field (last axis of 3); inferred when
        unambiguous (see the module's ``_along``), required for 3 particles and 3 values.
    """
    n = _check_porosity(porosity)
    gp = np.asarray(pressure_gradient, dtype=float)
    v = _measure("volume", volume, "m³")
    _broadcastable(("volume", v), ("porosity", n))
    return -_along(gp, v / (1.0 - n), vector, "pressure_gradient")


def cgm_s_drag(
    pressure_gradient, area, porosity, specific_surface, rho_s, *, vector: bool | None = None
) -> np.ndarray:
    r"""CGM-S drag on a particle [N].

    .. math:: \mathbf F_{Dp} = \frac{-(\nabla P - \rho_w \mathbf g)}{\rho_s (1 - n) S_s} A_p

    Eq. 5.12 of the study (eq. 5.11 with the specific surface S_s = total surface / total
    solid mass). The study calls A_p the projected area, but eq. 5.12 only holds with the
    same measure as S_s: ``area`` is the particle's full surface (πd² for a sphere), and
    passing the projected πd²/4 gives a drag 4 times too small.

    Parameters
    ----------
    pressure_gradient : array_like
        Driving gradient ∇P − ρ_w g [Pa/m], scalar or (..., 3).
    area : array_like
        Particle surface A_p [m²] (full surface, see above).
    porosity : array_like
        Porosity of the REV (broadcast with ``area`` as in :func:`cgm_v_drag`).
    specific_surface : array_like
        S_s of the REV [m²/kg], > 0 (broadcast likewise).
    rho_s : float
        Solid density [kg/m³], > 0.
    vector : bool, optional
        As for :func:`cgm_v_drag`.
    """
    n = _check_porosity(porosity)
    gp = np.asarray(pressure_gradient, dtype=float)
    rho_s = _positive("rho_s", rho_s, "kg/m³")
    ss = _measure("specific_surface", specific_surface, "m²/kg", positive=True)
    a = _measure("area", area, "m²")
    _broadcastable(("area", a), ("porosity", n), ("specific_surface", ss))
    return -_along(gp, a / (rho_s * (1.0 - n) * ss), vector, "pressure_gradient")


def _broadcastable(*named) -> None:
    """Shapes that broadcast by numpy's rules (trailing axes first), else a ValueError.

    A per-REV value for particles laid out as (M REVs, N particles) needs the shape (M, 1):
    a (M,) array lines up with the particles' axis instead.
    """
    try:
        np.broadcast_shapes(*(np.shape(a) for _, a in named))
    except ValueError:
        shapes = ", ".join(f"{k} {np.shape(a)}" for k, a in named)
        raise ValueError(
            f"{shapes} do not broadcast (numpy's rules, trailing axes first: one value per REV "
            "for (M, N) particle arrays has shape (M, 1))"
        ) from None


def darcy_velocity(conductivity, head_gradient) -> np.ndarray:
    """Darcy (superficial) velocity [m/s], ``v = −K ∇h`` (eqs. 5.4, 4.1; 3.7 in 1-D).

    Parameters
    ----------
    conductivity : array_like
        Hydraulic conductivity K [m/s].
    head_gradient : array_like
        Hydraulic-head gradient ∇h [-].
    """
    return -np.asarray(conductivity, dtype=float) * np.asarray(head_gradient, dtype=float)


def darcy_total_drag(
    velocity, volume, conductivity, gamma_w: float = GAMMA_W, *, vector: bool | None = None
) -> np.ndarray:
    """Total drag on the particles of an REV [N], ``F_D = γ_w V v / K`` (eq. 5.7).

    Eq. 5.7 gives the force on the fluid, ``−γ_w V v / K``; the drag on the particles is its
    opposite, along the flow.

    Parameters
    ----------
    velocity : array_like
        Darcy velocity v [m/s].
    volume : array_like
        REV volume V [m³].
    conductivity : array_like
        Hydraulic conductivity K [m/s].
    gamma_w : float
        Unit weight of water [N/m³].
    vector : bool, optional
        Whether ``velocity`` is a vector field (last axis of 3); as for :func:`cgm_v_drag`.
    """
    v = np.asarray(velocity, dtype=float)
    k = _measure("conductivity", conductivity, "m/s", positive=True)
    vol = _measure("volume", volume, "m³")
    return _along(v, _positive("gamma_w", gamma_w, "N/m³") * vol / k, vector, "velocity")


def specific_surface(areas, volumes, rho_s) -> np.ndarray:
    """Specific surface S_s = total surface / total solid mass [m²/kg] (eq. 4.11; in 5.12).

    Parameters
    ----------
    areas, volumes : array_like
        Surfaces [m²] and volumes [m³] of the particles, along the last axis.
    rho_s : float
        Solid density [kg/m³].
    """
    rho_s = _positive("rho_s", rho_s, "kg/m³")
    a = np.sum(np.asarray(areas, dtype=float), axis=-1)
    v = np.sum(np.asarray(volumes, dtype=float), axis=-1)
    if np.any(~(v > 0)):
        raise ValueError("the particles have no volume")
    return a / (rho_s * v)


def kozeny_carman_conductivity(
    porosity,
    specific_surface,
    rho_s: float,
    A: float | None = None,
    rho_w: float = RHO_W,
    mu: float = MU_WATER,
    g: float = G,
) -> np.ndarray:
    r"""Kozeny–Carman hydraulic conductivity [m/s] (eq. 4.8; Chapuis & Aubertin 2003).

    .. math:: K = \frac{A\, n^3}{D_R^2 S_s^2 (1 - n)^2},\qquad D_R = \gamma_s/\gamma_w

    with S_s in m²/kg. ``A`` is dimensional (m⁵ s⁻¹ kg⁻²). The classical Kozeny–Carman law,
    k = n³ / (C_KC (1 − n)² S_v²) with S_v = ρ_s S_s the surface per solid volume and
    C_KC = 5, gives ``A = g / (μ ρ_w C_KC)`` ≈ 1.96 for water at 20 °C: the default.
    Chapter 3 of the thesis quotes K = 1.34e-3 m/s for its fine layer (n = 0.37, d = 0.346 mm,
    ρ_s = 2500 kg/m³), which corresponds to A = 10^0.5 ≈ 3.16 (Chapuis & Aubertin's constant).
    The range 0.29–0.51 quoted with eq. 4.8 is that of log₁₀ A: eq. 2.11 of the thesis writes
    the same law as log K = A_c + log[n³ / ((1 − n)² S_s² D_R²)], so A = 10^A_c ≈ 1.95–3.24.
    The default therefore gives K = 8.3e-4 m/s for that layer, 38 % below the thesis's value:
    reproduce Chapters 3–4 with ``A = 10**0.5``. An ``A`` below 1 is most likely A_c passed
    for A (K 5–8 times too small) and is warned about.

    The law is for packed beds (n up to about 0.5–0.6). It does not tend to Stokes' drag as
    n → 1: for one sphere per REV, Darcy with this K gives F / (3πμdU) = 10 (1 − n) / n³,
    which tends to 0 and is ~16 times below Hasimoto's dilute-array drag at a solid fraction
    of 0.01.

    Parameters
    ----------
    porosity : array_like
        Porosity n in (0, 1).
    specific_surface : array_like
        S_s, total surface / total solid mass [m²/kg].
    rho_s : float
        Solid density [kg/m³] (D_R = ρ_s / ρ_w).
    A : float, optional
        Empirical factor [m⁵ s⁻¹ kg⁻²], > 0 (10^A_c, typically 1.95–3.24); default
        g / (5 μ ρ_w).
    rho_w, mu, g : float
        Water density [kg/m³], viscosity [Pa·s], gravity [m/s²].
    """
    n = _check_porosity(porosity)
    if np.any(n <= 0):
        raise ValueError(
            f"porosity must be in (0, 1) for a Kozeny–Carman conductivity, got {porosity!r}"
        )
    ss = np.asarray(specific_surface, dtype=float)
    if np.any(~(ss > 0)):
        raise ValueError(f"specific_surface must be > 0 m²/kg, got {specific_surface!r}")
    if A is None:
        A = g / (5.0 * mu * rho_w)
    elif not (math.isfinite(A) and A > 0):
        raise ValueError(f"A = {A!r} must be > 0 m⁵ s⁻¹ kg⁻² (10^A_c, typically 1.95–3.24)")
    elif A < 1.0:
        warnings.warn(
            f"Kozeny–Carman A = {A:g} < 1: the thesis's 0.29–0.51 are log10(A) (eq. 2.11); "
            f"A = 10^{A:g} = {10**A:.3g} is the factor of eq. 4.8",
            UserWarning,
            stacklevel=2,
        )
    dr = _positive("rho_s", rho_s, "kg/m³") / _positive("rho_w", rho_w, "kg/m³")
    return A * n**3 / (dr**2 * ss**2 * (1 - n) ** 2)


def specific_surface_binary(porosity, omega, R, r, rho_s: float) -> np.ndarray:
    r"""Specific surface of a coarse/fine sphere mixture [m²/kg] (eq. 4.12).

    .. math:: S_s = \frac{1}{\rho_s}\,\frac{3\Omega/R + 3(1 - n - \Omega)/r}{1 - n}

    Parameters
    ----------
    porosity : array_like
        Porosity n.
    omega : array_like
        Volume fraction of large particles Ω (of the whole volume).
    R, r : float
        Large and fine particle radii [m].
    rho_s : float
        Solid density [kg/m³].
    """
    n = _check_porosity(porosity)
    om = np.asarray(omega, dtype=float)
    if np.any(om < 0) or np.any(om > 1 - n + 1e-12):
        raise ValueError(f"omega must be in [0, 1 - n], got {omega!r}")
    R, r = _positive("R", R, "m"), _positive("r", r, "m")
    rho_s = _positive("rho_s", rho_s, "kg/m³")
    return (3 * om / R + 3 * (1 - n - om) / r) / (rho_s * (1 - n))


def permeability_from_conductivity(conductivity, rho_w: float = RHO_W, mu: float = MU_WATER, g=G):
    """Intrinsic permeability k = K μ / (ρ_w g) [m²]."""
    return np.asarray(conductivity, dtype=float) * mu / (rho_w * g)


def _measure(name: str, x, unit: str, positive: bool = False) -> np.ndarray:
    """``x`` as a float array, finite and >= 0 (> 0 if ``positive``), else a ValueError."""
    a = np.asarray(x, dtype=float)
    bad = ~np.isfinite(a) | ((a <= 0) if positive else (a < 0))
    if np.any(bad):
        rule = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be finite and {rule} {unit}, got {float(a[bad].flat[0])!r}")
    return a


def _positive(name: str, value, unit: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}={value!r} must be finite and > 0 {unit}")
    return v


def _check_porosity(porosity) -> np.ndarray:
    n = np.asarray(porosity, dtype=float)
    if np.any(~np.isfinite(n)) or np.any(n < 0) or np.any(n >= 1):
        raise ValueError(f"porosity must be in [0, 1), got {porosity!r}")
    return n
