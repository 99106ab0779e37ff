# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The drag network (Figs. 5.9 and 5.11 of the study)
#
# The shipped model (`dragnet.ann.load_model()`) was trained with Levenberg–Marquardt
# (`benchmarks/train_default.py`) on the committed `data/table51.csv`. Here we retrain it
# with the same settings (which must reproduce it when the data are the ones it was trained
# on), show the training curve, the parity plots of the network, CGM-V and CGM-S, and the
# metrics beside the study's. Then the Faxén baseline (`dragnet.faxen`), and whether it helps
# as an 8th input.

# %%
import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from _nb import DATA, figure_dir  # noqa: E402

from dragnet.ann import (  # noqa: E402
    evaluate_model,
    load_model,
    plot_parity,
    plot_training_curve,
    read_training_csv,
    train_from_csv,
)

model = load_model()
meta = model.metadata
print("shipped model:", meta["data"]["n_rows_used"], "rows,", meta["training"]["epochs"], "epochs")
print("features:", model.feature_names)
data = read_training_csv(DATA / "table51.csv", features=model.feature_names)
holdout_csv = DATA / "random_holdout.csv"
extra = {}
if holdout_csv.is_file():
    extra["holdout"] = read_training_csv(holdout_csv, features=model.feature_names)
print(f"table51.csv: {data.y.size} rows; holdout: {extra['holdout'].y.size if extra else 0}")

# %% [markdown]
# ## Retraining reproduces the shipped model (same rows, same seed)

# %%
seed = meta["params"]["random_state"]
tm = train_from_csv(
    DATA / "table51.csv",
    seed=seed,
    max_epochs=meta["params"]["max_epochs"],
    target_transform=meta["params"]["target_transform"],
)
# the rows training used (the log target leaves out the non-positive drags)
same_rows = tm.data.case_ids_sha256 == meta["data"]["case_ids_sha256"]
# the same weights are promised on the same numpy build only (its BLAS sums in its own order)
same_build = meta["versions"].get("numpy") == np.__version__
if same_rows and same_build:
    for (wa, ba), (wb, bb) in zip(tm.model.layers, model.layers, strict=True):
        np.testing.assert_allclose(wa, wb, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ba, bb, rtol=1e-9, atol=1e-12)
    print("retrained weights equal the shipped ones")
else:
    # another numpy build (its BLAS sums in another order, and LM's path may part from the
    # shipped one's): the retrained network must still be a trained one: test R2 >= 0.99, which
    # 29 of the 30 seeds of benchmarks/results/train_default.txt reach (the shipped 0.99993)
    assert same_rows, "the dataset changed since the shipped model was trained: retrain it"
    worst = max(
        float(np.max(np.abs(wa - wb)) / np.max(np.abs(wb)))
        for (wa, _), (wb, _) in zip(tm.model.layers, model.layers, strict=True)
    )
    built = meta["versions"].get("numpy")
    print(f"numpy {np.__version__}, not {built}: the weights differ by {worst:.1e} (relative)")
    test = evaluate_model(tm.model, tm.data).sets["test"]
    r2, bands = test.metrics["network"].r2, test.bands["network"]
    print(f"retrained: test R2 {r2:.5f}, band medians {[round(b.median, 4) for b in bands]}")
    assert r2 >= 0.99, r2
h = tm.estimator.history_
plot_training_curve(h.as_dict(), tm.estimator.best_epoch_, figure_dir() / "training_curve.png")
print(f"best epoch {tm.estimator.best_epoch_} of {int(h.epoch[-1])}")

# %% [markdown]
# ## Metrics beside the study's (SPEC §4)

# %%
ev = evaluate_model(model, data, extra=extra)
STUDY = {"network": (3.8e-5, 0.999), "cgm_s": (0.0028, 0.8704), "cgm_v": (0.0032, 0.8307)}
print(f"{'set':8s} {'predictor':9s} {'MSE':>10s} {'RMSE':>10s} {'R2':>8s}  study RMSE / R2")
for name in [n for n in ("test", "holdout") if n in ev.sets]:
    for p in ("network", "cgm_s", "cgm_v"):
        m = ev.sets[name].metrics[p]
        srmse, sr2 = STUDY[p]
        print(f"{name:8s} {p:9s} {m.mse:10.3e} {m.rmse:10.3e} {m.r2:8.4f}  {srmse:g} / {sr2:g}")
for name in [n for n in ("test", "holdout") if n in ev.sets]:
    plot_parity(ev.sets[name], figure_dir() / f"parity_{name}.png", title=f"{name} set")
print(ev.table())

# %% [markdown]
# The study's headline is that the network beats both coarse-grid weightings. On the test
# split it must at least beat CGM-V (asserted). Whether it beats CGM-S, on the test split and
# off the grid, is printed, not assumed.

# %%
m = ev.sets["test"].metrics
assert m["network"].mse < m["cgm_v"].mse
for name in [n for n in ("test", "holdout") if n in ev.sets]:
    m = ev.sets[name].metrics
    verdict = "beats" if m["network"].mse < m["cgm_s"].mse else "does NOT beat"
    print(f"{name}: the network {verdict} CGM-S ({data.y.size} training-pool rows)")

# %% [markdown]
# ## Faxén's law on the skeleton flow: a baseline, and an 8th input
#
# `faxen` (a column of the dataset) is Faxén's drag 3πμd(u + d²/24 ∇²u) from the skeleton-only
# flow at the sphere's centre. It misses the walls' reflections of the sphere's disturbance,
# so it underestimates, increasingly with d/D.

# %%
import pandas as pd  # noqa: E402

df = pd.read_csv(DATA / "table51.csv")
df = df[df.status == "ok"]
rel = {c: (df[c] / df.fem_drag - 1) for c in ("faxen", "cgm_s", "cgm_v")}
bands = pd.cut(df.d_over_D, [0, 0.025, 0.05, 0.1, 0.2, 0.4, 1.0])
table = pd.DataFrame({k: v.abs().groupby(bands, observed=True).median() for k, v in rel.items()})
print("median |relative error| by d/D band:")
print(table.round(3).to_string())
assert (rel["faxen"] < 0).mean() > 0.9  # Faxén is a lower bound nearly everywhere

# %%
tm8 = train_from_csv(
    DATA / "table51.csv",
    features=(*model.feature_names, "faxen"),
    seed=seed,
    max_epochs=meta["params"]["max_epochs"],
    target_transform=meta["params"]["target_transform"],
)
extra8 = {}
if holdout_csv.is_file():
    extra8["holdout"] = read_training_csv(holdout_csv, features=tm8.model.feature_names)
ev8 = evaluate_model(tm8.model, tm8.data, extra=extra8)
ev7 = evaluate_model(tm.model, tm.data, extra=extra)
print("with vs without the Faxén input (same seed and split):")
for name in [n for n in ("test", "holdout") if n in ev8.sets]:
    a, b = ev7.sets[name], ev8.sets[name]
    med7 = np.median(np.abs(a.predictions["network"] / a.y_true - 1))
    med8 = np.median(np.abs(b.predictions["network"] / b.y_true - 1))
    print(
        f"  {name}: R2 {a.metrics['network'].r2:.4f} -> {b.metrics['network'].r2:.4f}, "
        f"median rel. error {med7:.2%} -> {med8:.2%}"
    )
