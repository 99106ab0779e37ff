# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # CGM-V and CGM-S against the FEM drag (Figs. 5.6 and 5.8 of the study)
#
# For every small-sphere size d/D we show the distribution of the FEM drag on the small
# sphere over all its grid positions (box plots; normalised by ΔP·L²) and the two coarse-grid
# weightings, which depend on d only: CGM-V (volume share, eq. 5.9) and CGM-S (surface share,
# eq. 5.12). A weighting is called *usable* at a d/D when it lies within ±25 % of the median
# FEM drag there (the position scatter itself is of that order).

# %%
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _nb import figure_dir, load_table51  # noqa: E402

TOL = 0.25  # "usable": |CGM / median FEM - 1| <= TOL
df = load_table51()
print(f"{len(df)} FEM cases:", df.groupby("packing").size().to_dict())

# %%
summary = (
    df.groupby(["packing", "d_over_D"])
    .agg(
        n=("fem_drag", "size"),
        fem_median=("fem_drag", "median"),
        fem_q1=("fem_drag", lambda s: s.quantile(0.25)),
        fem_q3=("fem_drag", lambda s: s.quantile(0.75)),
        cgm_v=("cgm_v", "first"),
        cgm_s=("cgm_s", "first"),
    )
    .reset_index()
)
summary["ratio_v"] = summary.cgm_v / summary.fem_median
summary["ratio_s"] = summary.cgm_s / summary.fem_median
summary["usable_v"] = (summary.ratio_v - 1).abs() <= TOL
summary["usable_s"] = (summary.ratio_s - 1).abs() <= TOL
print(summary.round(5).to_string(index=False))

# %%
packings = [p for p in ("SC", "BCC", "FCC") if p in set(df.packing)]
fig, axes = plt.subplots(1, len(packings), figsize=(5 * len(packings), 4.2), squeeze=False)
for ax, p in zip(axes[0], packings, strict=True):
    sub = df[df.packing == p]
    sizes = sorted(sub.d_over_D.unique())
    data = [sub.fem_drag[sub.d_over_D == s].to_numpy() for s in sizes]
    width = 0.6 * (np.min(np.diff(sizes)) if len(sizes) > 1 else 0.01)
    ax.boxplot(data, positions=sizes, widths=width, manage_ticks=False, showfliers=True)
    s = summary[summary.packing == p]
    ax.plot(s.d_over_D, s.cgm_v, "o-", ms=3, label="CGM-V (volume)")
    ax.plot(s.d_over_D, s.cgm_s, "s-", ms=3, label="CGM-S (surface)")
    ax.set_yscale("log")
    ax.set_xlabel("d/D")
    ax.set_title(f"{p} ({len(sub)} cases)")
axes[0][0].set_ylabel("drag on the small sphere / (ΔP L²)")
axes[0][0].legend()
fig.tight_layout()
fig.savefig(figure_dir() / "cgm_vs_fem.png", dpi=120)

# %% [markdown]
# ## Where each weighting is usable, in numbers

# %%
for p in packings:
    s = summary[summary.packing == p]
    for w in ("v", "s"):
        ok = s.d_over_D[s[f"usable_{w}"]].round(4).tolist()
        print(f"{p} CGM-{w.upper()}: usable at d/D = {ok if ok else 'none'}")

# %% [markdown]
# These claims are checked on the data, and the assertions follow the data:
#
# - Below d/D = 0.44, the study's limit for the coarse-grid method, CGM-V underestimates the
#   median FEM drag at every size that has at least 5 FEM cases (a median of fewer positions
#   says little: the drag varies by a factor of up to ~100 with position, see notebook 02). It is
#   never within ±25 % there, because a volume share ∝ d³ cannot follow a drag that grows
#   roughly ∝ d.
# - CGM-S (∝ d²) is closer than CGM-V at those sizes, but it still underestimates the
#   smallest SC spheres by more than half.
# - In SC, the CGM-S/FEM ratio grows with d/D (fitted power > 0).

# %%
below = summary[(summary.d_over_D < 0.44) & (summary.n >= 5)]
print(f"{len(below)} sizes below d/D = 0.44 with >= 5 cases")
assert len(below) >= 4
assert (below.ratio_v < 1 - TOL).all(), below[below.ratio_v >= 1 - TOL]
assert (below.ratio_v < below.ratio_s).all()
sc = summary[summary.packing == "SC"].sort_values("d_over_D")
assert sc.ratio_s.iloc[0] < 0.5 and sc.n.iloc[0] >= 10
slope = np.polyfit(np.log(sc.d_over_D), np.log(sc.ratio_s), 1)[0]
print(f"SC: CGM-S / median FEM ~ (d/D)^{slope:.2f}")
assert slope > 0
