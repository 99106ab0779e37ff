"""Sign conventions, stated once.

* The fluid mesh's facet normal ``n_f`` (``ufl.FacetNormal``) points out of the fluid, i.e.
  *into* a sphere. A sphere's own outward normal is ``n_s = −n_f``.
* Cauchy stress ``σ = −p I + μ (∇u + ∇uᵀ)``.
* Force of the fluid on a sphere: ``F = ∮ σ n_s dS = −∮ σ n_f dS``.
* Variational ("reaction") force: with ``R(w) = a((u, p), (w, 0)) − ℓ(w)`` the residual of the
  momentum equation, Green's formula gives ``R(w) = ∮ (σ n_f)·w dS`` for any ``w`` vanishing
  on every other Dirichlet boundary, so ``F·e_k = −R(w)`` with ``w = e_k`` on the sphere.
"""

from __future__ import annotations

__all__ = ["stress", "traction_on_solid", "force_from_residual"]


def stress(u, p, mu):
    """Cauchy stress σ = −pI + μ(∇u + ∇uᵀ) (UFL)."""
    import ufl

    return -p * ufl.Identity(len(u)) + mu * (ufl.grad(u) + ufl.grad(u).T)


def traction_on_solid(u, p, mu, n_fluid):
    """Traction of the fluid on a solid wall, σ n_s = −σ n_f (UFL), n_f the FacetNormal."""
    import ufl

    return -ufl.dot(stress(u, p, mu), n_fluid)


def force_from_residual(residual_sum):
    """Force on a body from the residual summed over its wall degrees of freedom: F = −R."""
    return -residual_sum
