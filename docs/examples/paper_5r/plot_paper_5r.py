"""
The paper's study of the planar 5R
==================================

Durango et al. (2010) calibrate a planar five-bar (5R) mechanism in simulation: the real
parameters of their Table 2, 18 poses per leg designed by maximising the observability index
O1, Gaussian noise of standard deviation 1e-4 (m, rad) on the measured pose and on the joint
readings. This example repeats that study with the Python API, for both strategies, and draws
the paper's Figure 3 (parameter errors before and after calibration) and Figure 4 (the local
positioning error over the maximal inscribed workspace, with the designed poses). It is what
``pmcal demo`` does.
"""

import matplotlib.pyplot as plt
import numpy as np

import pmcal

model = pmcal.build_model("planar-5r")
spec = model.spec
print(spec.description)
print("parameters per leg:", ", ".join(f"{p.name} [{p.unit}]" for p in spec.leg.parameters))
print("working mode:", spec.working_mode, "| assembly mode:", spec.assembly_mode)
print("usable workspace:", model.workspace().describe())

# %%
# Calibrate a virtual mechanism
# -----------------------------
# :class:`pmcal.VirtualMechanism` plays the real robot: the controller commands the joints from
# the *nominal* inverse kinematics, the mechanism goes where its *real* forward kinematics takes
# it, and the pose and the encoders are read with noise. Both strategies measure 36 poses.

source = pmcal.VirtualMechanism(model)  # Table 2's real parameters, the plugin's noise model
results = {}
for strategy in ("divide-and-conquer", "traditional"):
    protocol = pmcal.CalibrationProtocol(model, strategy=strategy, poses_per_leg=18, seed=0)
    results[strategy] = protocol.run(source)

for strategy, res in results.items():
    acc = res.accuracy
    print(f"{strategy:>19}: {len(res.measurements)} poses, {res.measured_numbers} numbers measured; "
          f"workspace RMS {acc['rms_before']:.3e} m before, {acc['rms_after']:.3e} m after; "
          f"O1 per leg {[round(lo.observability['O1'], 3) for lo in res.legs]}")

# %%
# The identified parameters of leg 1, with their reported standard errors:

res = results["divide-and-conquer"]
lo = res.legs[0]
for j, name in enumerate(model.parameter_names):
    print(f"{name:>6}: nominal {res.nominal.array[0, j]: .5f}  real {res.real.array[0, j]: .5f}  "
          f"estimated {lo.estimate[j]: .6f} +- {lo.std[j]:.1e}")

# %%
# Figure 3: residual parameter errors
# -----------------------------------
# Before calibration the error is :math:`|\text{real} - \text{nominal}|`, after it
# :math:`|\text{real} - \text{estimated}|`. The errors span several decades, so their magnitudes
# are drawn on a logarithmic axis; each parameter's SI unit is in its label.

names = [f"{p.name} [{p.unit}]" for p in spec.leg.parameters]
series = [("before (nominal)", np.abs(res.real.array - res.nominal.array))]
series += [(f"after, {s}", np.abs(r.real.array - r.parameters.array)) for s, r in results.items()]
fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
x = np.arange(len(names))
width = 0.8 / len(series)
for k, ax in enumerate(axes):
    for i, (label, err) in enumerate(series):
        ax.bar(x + (i - 1) * width, np.maximum(err[k], 1e-12), width, label=label)
    ax.set_yscale("log")
    ax.set_ylabel("|real - estimated|")
    ax.set_title(f"leg {model.legs[k]}")
    ax.grid(True, axis="y", alpha=0.3)
axes[1].set_xticks(x, names)
fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize="small")
fig.suptitle("planar 5R: parameter errors before and after calibration (SI units)")

# %%
# Calibration brings most errors down by one or two decades. It is one noisy run: a parameter
# whose nominal error was already near the noise level (leg 2's ``gamma`` here) can come out no
# better, and the two strategies do not rank the same way on every parameter. The Monte Carlo
# example :doc:`/auto_examples/comparison/plot_compare_strategies` looks at the spread.

# %%
# Figure 4: local positioning error over the workspace
# ----------------------------------------------------
# At each grid pose, command the joints from the nominal (before) or calibrated (after) inverse
# kinematics, let the real mechanism move, and measure the distance to the target
# (:func:`pmcal.positioning_errors`). The circle is the usable workspace (the maximal inscribed
# disc with conditioning margin 0.3); the markers are the poses designed for each leg.

ws = model.workspace()
grid = ws.grid(2500)
before = pmcal.positioning_errors(model, grid, res.nominal, res.real)["position"]
after = pmcal.positioning_errors(model, grid, res.parameters, res.real)["position"]
desc = ws.describe()
t = np.linspace(0, 2 * np.pi, 361)
fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), layout="constrained")
for ax, err, title, scale, unit in ((axes[0], before, "before (nominal model)", 1e3, "mm"),
                                     (axes[1], after, "after divide and conquer", 1e6, "µm")):
    art = ax.tricontourf(grid[:, 0], grid[:, 1], err * scale, levels=20, cmap="viridis")
    fig.colorbar(art, ax=ax, label=f"position error [{unit}]")
    ax.plot(desc["center"][0] + desc["radius"] * np.cos(t), desc["center"][1] + desc["radius"] * np.sin(t), "k-", lw=1)
    ax.set_title(f"{title}: RMS {np.sqrt(np.mean(err**2)) * scale:.3g} {unit}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
for leg_outcome, marker in zip(res.legs, "o^"):
    p = leg_outcome.poses
    axes[1].plot(p[:, 0], p[:, 1], marker, mfc="w", mec="k", ls="none", label=f"poses of leg {leg_outcome.leg}")
axes[1].legend(fontsize="small", loc="lower center")

# %%
# The error after calibration is about a hundred times smaller, down to the level of the
# measurement noise; the designed poses gather on the border of the workspace, where the leg's
# identification Jacobian varies most.
#
# Table 3: computational and measurement costs
# --------------------------------------------
# (:ref:`corrected <table3>`: the normal matrices are parameters by parameters.)

for strategy, r in results.items():
    c = r.cost
    print(f"{strategy:>19}: normal matrices {c['regressor']}, inversion cost {c['inversion_cost']}, "
          f"measured numbers {c['measurements']}")
