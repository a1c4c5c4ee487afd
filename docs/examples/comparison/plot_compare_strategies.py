"""
Divide and conquer against the traditional method
=================================================

The paper concludes that identifying each leg on its own gives a better estimate than the
traditional method, which identifies every parameter at once from common poses. Here both are
run many times on the planar 5R, with fresh measurement noise each trial, at equal numbers of
measured poses (36), and we look at the distribution of the workspace RMS positioning error
after calibration, beside pmcal's recommended protocol (per-leg I-optimal designs, every encoder
read, every leg identified at once by errors-in-variables weighted least squares).
``pmcal compare planar-5r --trials 500 --seed 0`` is the same study on the command line; the
:ref:`method page <dc-vs-traditional>` discusses its numbers and
:ref:`recommended-protocol` the bound.
"""

import os

import matplotlib.pyplot as plt
import numpy as np

import pmcal

model = pmcal.build_model("planar-5r")
TRIALS = 60 if os.environ.get("PMCAL_DOCS_QUICK") else 200

plain = pmcal.monte_carlo(model, trials=TRIALS, seed=0, n_grid=300,
                          strategies=("divide-and-conquer", "traditional", "recommended"), bound=True)
pooled = pmcal.monte_carlo(model, trials=TRIALS, seed=0, n_grid=300, pooled=True,
                           strategies=("divide-and-conquer",))

runs = {
    "divide and conquer": plain.statistics["divide-and-conquer"],
    "divide and conquer, pooled": pooled.statistics["divide-and-conquer"],
    "traditional": plain.statistics["traditional"],
    "recommended": plain.statistics["recommended"],
}
for name, st in runs.items():
    print(f"{name:>27}: {st.measured_poses} poses, {st.converged.sum()}/{TRIALS} converged, "
          f"median workspace RMS {np.median(st.rms_after):.3e} m, "
          f"95th percentile {np.percentile(st.rms_after, 95):.3e} m")

# %%
# Workspace accuracy
# ------------------
# Without pooling, divide and conquer identifies each leg from the 18 poses designed for it and
# reads only that leg's encoder there; the traditional method reads both encoders at each of
# its 36 poses, so each leg gets twice as many residuals. With pooling, divide and conquer also
# uses every encoder reading at every measured pose.

fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
allv = np.concatenate([st.rms_after for st in runs.values()]) * 1e6
bins = np.linspace(allv.min(), np.percentile(allv, 99.5), 35)
for name, st in runs.items():
    ax.hist(st.rms_after * 1e6, bins=bins, histtype="step", lw=2,
            label=f"{name} (median {np.median(st.rms_after) * 1e6:.1f} µm)")
ax.set_xlabel("workspace RMS position error after calibration [µm]")
ax.set_ylabel("trials")
ax.set_title(f"planar 5R, {TRIALS} trials per strategy, 36 measured poses, noise 1e-4 (m, rad)")
ax.legend(fontsize="small")

# %%
# The traditional method is the more accurate of the paper's two at equal numbers of poses, and
# pooling nearly closes the gap: with ordinary least squares the difference is the number of
# residuals each leg gets (the traditional identification matrix is block diagonal). The
# recommended protocol adds the weighted estimator and designs for it, and reaches the
# Cramér-Rao bound of its poses, close to the bound of the best possible 36 poses:

for name, b in plain.bounds.items():
    print(f"{name:>27}: Cramér-Rao bound of its poses {b['predicted_rms']:.3e} m, of the best "
          f"{b['poses']} poses {b['bound_rms']:.3e} m")

# %%
#
# Parameter errors, reported standard errors and the Cramér-Rao bound
# -------------------------------------------------------------------
# For each parameter: the Monte Carlo spread of the error, relative to the standard error each
# trial reported and to the Cramér-Rao bound. Ratios near 1 mean the reported uncertainties can
# be trusted; the spread of ordinary least squares lies a little above the bound. With a few
# hundred trials each ratio is itself uncertain by about 5 % (``1 / sqrt(2 * trials)``), so
# single bars below 1 are sampling noise.

names = [f"{leg}.{p}" for leg in model.legs for p in model.parameter_names]
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained")
x = np.arange(len(names))
for i, (name, st) in enumerate(runs.items()):
    ax1.bar(x + (i - 1.5) * 0.2, (st.error_std / st.crb_std).ravel(), 0.2, label=name)
    ax2.plot(x, (st.error_std / st.predicted_std).ravel(), "o-", label=name)
ax1.axhline(1, color="k", lw=0.8)
ax1.set_ylabel("error std / Cramér-Rao bound")
ax1.set_ylim(0.8, None)
ax2.axhline(1, color="k", lw=0.8)
ax2.set_ylabel("error std / reported std")
for ax in (ax1, ax2):
    ax.set_xticks(x, names, rotation=60)
ax1.legend(fontsize="small")
ax1.set_title("spread against the Cramér-Rao bound")
ax2.set_title("spread against the reported standard error")

# %%
# The spread of each strategy, parameter by parameter (leg 1), in SI units:

for j, p in enumerate(model.parameter_names):
    print(f"{p:>6}: " + "   ".join(f"{name} {st.error_std[0, j]:.2e}" for name, st in runs.items()))
