"""
Pose design and the observability indices
=========================================

Which poses should be measured to identify a leg? Divide and conquer designs, for each leg, the
poses that make that leg's parameters observable. This example compares three designs of 18
poses for leg 1 of the planar 5R, all drawn from the same pool of candidate poses in the usable
workspace:

* **O1** (D-optimal): maximise Borm and Menq's index
  :math:`O_1 = (s_1 \\cdots s_n)^{1/n} / \\sqrt N` by the exchange algorithm (the paper);
* **I-optimal**: minimise the positioning error the design predicts, averaged over the workspace;
* **random**: 18 candidates drawn at random (the median of 200 random draws is shown).

For each we compute the five observability indices O1..O5 and the workspace RMS positioning
error the design predicts from the parameter covariance (first order, for the mechanism's noise).
"""

import matplotlib.pyplot as plt
import numpy as np

import pmcal

model = pmcal.build_model("planar-5r")
ws = model.workspace()
rng = np.random.default_rng(0)
pool = ws.sample(2000, rng)          # candidate poses (m)
leg = 0
phi = model.nominal.array[leg]
C_pool = model.identification_jacobian(leg, pool, phi)   # (2000, 6): one row dq/dphi per pose
print("candidate pool:", C_pool.shape)

# %%
# The designs
# -----------
# :func:`pmcal.exchange_design` takes the identification-matrix rows of the pool. The I-optimal
# criterion also needs the workspace-averaged error sensitivity ``W`` of this leg
# (:func:`pmcal.prediction_matrix`).

grid = ws.grid(400)
W = pmcal.prediction_matrix(model, model.nominal, grid, leg)
d_opt = pmcal.exchange_design(C_pool, 18, criterion="O1", seed=0)
i_opt = pmcal.exchange_design(C_pool, 18, criterion="I", prediction=W, seed=0)
print(f"O1 design: {d_opt.exchanges} exchanges, converged {d_opt.converged}")
print(f"I  design: {i_opt.exchanges} exchanges, converged {i_opt.converged}")

# %%
# Indices and predicted error
# ---------------------------
# For ordinary least squares with the errors-in-variables noise ``S = sigma_q^2 + G Sigma_r G^T``,
# the covariance of leg 1's parameters is the sandwich ``H C^T S C H`` with ``H = (C^T C)^-1``;
# :func:`pmcal.predicted_errors` turns a covariance into the expected position error at each pose.

noise = model.spec.noise
L, n = model.n_legs, model.n_params


def evaluate(idx):
    poses = pool[idx]
    C = C_pool[idx]
    _, _, G = model.leg_jacobians(leg, poses, phi)
    S = noise.joint**2 + (G**2).sum(axis=1) * noise.pose**2
    H = np.linalg.inv(C.T @ C)
    cov_leg = H @ (C.T * S) @ C @ H
    cov = np.zeros((L * n, L * n))
    cov[:n, :n] = cov_leg          # only leg 1 is uncertain here
    err = pmcal.predicted_errors(model, model.nominal, cov, grid)
    return pmcal.observability_indices(C), float(np.sqrt(np.mean(err**2)))


rows = {"O1 (exchange)": evaluate(d_opt.indices), "I-optimal (exchange)": evaluate(i_opt.indices)}
random = [evaluate(rng.choice(len(pool), 18, replace=False)) for _ in range(200)]
rand_rms = np.array([r[1] for r in random])
median = int(np.argsort(rand_rms)[len(rand_rms) // 2])
rows["random (median of 200)"] = random[median]

print(f"{'design':>24} " + " ".join(f"{k:>9}" for k in ("O1", "O2", "O3", "O4", "O5")) + "  predicted RMS")
for name, (obs, rms) in rows.items():
    print(f"{name:>24} " + " ".join(f"{obs[k]:9.3g}" for k in ("O1", "O2", "O3", "O4", "O5")) + f"  {rms:.3e} m")

# %%
# The O1 design has the largest O1, as it must; the I-optimal design gives up a little O1 for a
# lower predicted error over the workspace, the quantity a user usually cares about. Random
# poses are much worse on both counts.
#
# Where the designs put their poses
# ---------------------------------
# Leg 1's base joint is at A1 = (-0.5, 0) m, below the workspace. The optimised designs put
# their poses on the border of the workspace, in a few clusters, where the rows of the
# identification matrix differ most; a random design spreads them over the disc.

t = np.linspace(0, 2 * np.pi, 361)
c, r = ws.describe()["center"], ws.describe()["radius"]
fig, axes = plt.subplots(1, 3, figsize=(12, 5.2), layout="constrained")
designs = {"O1": d_opt.indices, "I-optimal": i_opt.indices,
           "random": rng.choice(len(pool), 18, replace=False)}
for ax, (name, idx) in zip(axes, designs.items()):
    ax.plot(pool[:, 0], pool[:, 1], ".", color="0.85", ms=2, label="candidates")
    ax.plot(pool[idx, 0], pool[idx, 1], "o", mfc="C1", mec="k", label="designed poses")
    ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), "k-", lw=1)
    ax.set_title(f"{name} design, leg 1")
    ax.set_xlabel("x [m]")
    ax.set_aspect("equal")
axes[0].set_ylabel("y [m]")
fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=2, fontsize="small")

# %%
# Indices side by side
# --------------------
# Each index relative to the O1 design's, and the distribution of the predicted RMS error of
# the 200 random designs against the two optimised ones.

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
keys = ["O1", "O2", "O3", "O4", "O5"]
ref = rows["O1 (exchange)"][0]
x = np.arange(len(keys))
for i, (name, (obs, _)) in enumerate(rows.items()):
    ax1.bar(x + (i - 1) * 0.27, [obs[k] / ref[k] for k in keys], 0.27, label=name)
ax1.set_xticks(x, keys)
ax1.set_ylabel("index / index of the O1 design")
ax1.legend(fontsize="small")
ax1.set_title("observability indices, leg 1")
ax2.hist(rand_rms * 1e6, bins=30, color="0.6", label="random designs")
for name, color in (("O1 (exchange)", "C0"), ("I-optimal (exchange)", "C1")):
    ax2.axvline(rows[name][1] * 1e6, color=color, lw=2, label=name)
ax2.set_xlabel("predicted workspace RMS position error from leg 1 [µm]")
ax2.set_ylabel("designs")
ax2.legend(fontsize="small")
ax2.set_title("predicted accuracy")
