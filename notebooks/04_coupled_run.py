# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # A coupled DEM–Darcy suffusion run with each drag law
#
# `examples/suffusion_column.py --demo` is a small column in the spirit of Chapter 4 of the
# thesis. Fines (d/D = 0.1) sit in a fixed simple-cubic skeleton, and downward seepage drives
# them. Every k DEM steps the YADE hook bins the porosity and specific surface per cell, then
# takes the Kozeny–Carman conductivity, solves the 1-D Darcy problem with dolfinx, and applies
# the drag of the chosen law with buoyancy. We run it with CGM-V, CGM-S and the network. Each
# run is a separate process: YADE holds one simulation per process.

# %%
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from _nb import ROOT, figure_dir  # noqa: E402

LAWS = ("cgm_v", "cgm_s", "network")
tmp = tempfile.TemporaryDirectory(prefix="dragnet-suffusion-")  # removed at the end
work = Path(tmp.name)
runs = {}
for law in LAWS:
    out = work / law
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, str(ROOT / "examples" / "suffusion_column.py"), "--demo"]
    cmd += ["--law", law, "--out", str(out), "--json", "--duration", "0.03"]
    if law == "network":  # predict_drag costs far more per update than a CGM law: less often
        cmd += ["--every", "200"]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    runs[law] = (summary, pd.read_csv(out / "suffusion.csv"))
    print(f"{law}: {summary['eroded_count']} of {summary['n_fines_initial']} fines eroded")
    extra = {k: v for k, v in summary.items() if "network" in k or "out_of_range" in k}
    if extra:
        print("   ", extra)

# %%
fig, ax = plt.subplots(figsize=(6, 4))
for law, (_summary, df) in runs.items():
    m0 = df.eroded_mass_kg.iloc[0] + df.remaining_mass_kg.iloc[0]
    ax.plot(df.time_s, df.eroded_mass_kg / m0, label=law)
ax.set_xlabel("time [s]")
ax.set_ylabel("eroded mass / initial mass of fines")
ax.set_title("suffusion column (demo): eroded mass against time")
ax.legend()
fig.tight_layout()
fig.savefig(figure_dir() / "suffusion_eroded_mass.png", dpi=120)

# %% [markdown]
# A caveat on the "network" curve. The shipped model is trained on the Table 5.1 grid, and
# it saw one fine per unit cell. A box in this column holds about 870 fines (3484 fines in
# 864 mm³, a box of 216 mm³), so its porosity and CGM shares lie outside that training
# range. `predict_drag` then falls back (policy `"cgm_s"`) to the CGM-S share of each fine's
# own box. That is a local, per-particle weighting, not the per-cell CGM-S law of the
# "cgm_s" curve. The network law also updates every 200 steps instead of 10, because
# `predict_drag` (exact box measures over those fines) costs many times a CGM update. The
# curves compare the coupling paths; they do not yet rank the drag laws.
#
# In numbers: the eroded fraction at the end of the run, and the bookkeeping of the fines'
# mass. Eroded plus remaining must equal the initial mass at every output time, and erosion
# never runs backwards.

# %%
for law, (summary, df) in runs.items():
    total = df.eroded_mass_kg + df.remaining_mass_kg
    np.testing.assert_allclose(total, total.iloc[0], rtol=1e-12)
    assert (np.diff(df.eroded_count) >= 0).all()
    assert (df.eroded_count + df.remaining_count == summary["n_fines_initial"]).all()
    por = df.filter(like="porosity_cell").to_numpy()
    assert ((por > 0) & (por < 1)).all()
    frac = df.eroded_mass_kg.iloc[-1] / total.iloc[0]
    print(f"{law:8s} eroded fraction {frac:.3f}; final porosity per cell {np.round(por[-1], 3)}")

# %% [markdown]
# CGM-S gives each fine its surface share of the cell's drag, CGM-V its volume share: a fine
# has more surface per volume than the skeleton, so CGM-S drives it harder and must erode
# more in the same time.

# %%
frac = {
    law: df.eroded_mass_kg.iloc[-1] / df.remaining_mass_kg.iloc[0] for law, (_, df) in runs.items()
}
assert frac["cgm_s"] > frac["cgm_v"], frac
tmp.cleanup()
