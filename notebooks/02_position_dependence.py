# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Position dependence of the drag on the smallest sphere (Fig. 5.7 of the study)
#
# The smallest sphere (d = 0.1 mm, d/D = 0.01) of the simple-cubic cell on the grid positions
# of the plane z = L/2, flow along +y. Beside it, the same map from Faxén's law on the
# skeleton-only flow (`dragnet.faxen`): a sphere this small barely disturbs the flow, so its
# drag should follow the local skeleton velocity.

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _nb import figure_dir, load_table51  # noqa: E402

from dragnet.faxen import faxen_drag  # noqa: E402

df = load_table51()
plane = df[(df.packing == "SC") & np.isclose(df.d, 1e-4) & np.isclose(df.z, 0.005)].copy()
print(f"{len(plane)} cases of SC, d = 0.1 mm, z = L/2")
plane["faxen"] = faxen_drag("SC", plane.d.to_numpy(), plane[["x", "y", "z"]].to_numpy())

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 4.5), sharey=True)
vmax = max(plane.fem_drag.max(), plane.faxen.max())
titles = ("FEM", "Faxén (skeleton flow)")
for ax, col, title in zip(axes, ("fem_drag", "faxen"), titles, strict=True):
    sc = ax.scatter(
        plane.x * 1e3, plane.y * 1e3, c=plane[col], s=140, marker="s", vmin=0, vmax=vmax
    )
    ax.set_xlabel("x [mm]")
    ax.set_title(f"{title}: drag / (ΔP L²)")
    ax.set_aspect("equal")
axes[0].set_ylabel("y [mm] (flow direction)")
fig.colorbar(sc, ax=axes, shrink=0.85)
fig.savefig(figure_dir() / "position_dependence_sc.png", dpi=120, bbox_inches="tight")

# %% [markdown]
# In numbers: the drag varies by a large factor over the plane, and its ranking follows the
# skeleton velocity at the sphere's centre (Spearman rank correlation).

# %%
spread = plane.fem_drag.max() / plane.fem_drag.min()
rank = plane[["fem_drag", "faxen"]].rank().corr().iloc[0, 1]
gap = 1 - plane.faxen / plane.fem_drag
print(f"max/min FEM drag over the plane: {spread:.1f}")
print(f"Spearman rank correlation FEM vs Faxén: {rank:.3f}")
print(f"Faxén below FEM by {gap.median():.1%} (median), {gap.min():.1%} .. {gap.max():.1%}")
assert len(plane) >= 40  # of the plane's 60 grid positions
assert spread > 2
assert rank > 0.9
assert gap.median() > 0  # walls' reflections raise the drag above the free-flow value
