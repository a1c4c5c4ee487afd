"""Figures of a calibration: parameter errors (Figure 3), error maps (Figure 4), Monte Carlo.

matplotlib is an optional dependency (``pip install 'pmcal[plot]'``); it is imported inside
each function and used through its object-oriented API with the Agg canvas, so importing
pmcal never imports matplotlib and no global backend is changed. Every file is written whole
or not at all: the figure is saved to a temporary file in the target folder, then moved into
place with :func:`os.replace`.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ._strategies import STRATEGIES, strategy_label
from .exceptions import DataError

if TYPE_CHECKING:  # pragma: no cover
    from ._model import KinematicModel
    from ._montecarlo import MonteCarloResult
    from ._pipeline import CalibrationResult

__all__ = ["plot_parameter_errors", "plot_error_map", "plot_monte_carlo"]

def _figure(**kwargs):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DataError("plotting needs matplotlib: pip install 'pmcal[plot]'") from exc
    fig = Figure(layout="constrained", **kwargs)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> Path:
    """Write ``fig`` to ``path`` atomically; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = path.suffix.lstrip(".").lower() or "png"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fig.savefig(fh, format=fmt, dpi=120)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; give it an ordinary file's mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def _length_scale(values: np.ndarray) -> tuple[float, str]:
    """Scale and unit label for lengths in metres: micrometres below 1 mm, else millimetres."""
    top = float(np.nanmax(values)) if values.size else 0.0
    return (1e6, "µm") if top < 1e-3 else (1e3, "mm")


def plot_parameter_errors(results: Mapping[str, CalibrationResult], path) -> Path:
    """Figure 3: residual parameter errors before and after calibration, per strategy.

    Before is ``|real - nominal|``, after ``|real - estimated|`` for each strategy; one panel
    per leg, grouped bars per parameter, on a logarithmic axis (the errors span several
    decades, so magnitudes are drawn). Each parameter's SI unit is in its tick label.

    Parameters
    ----------
    results : dict
        ``{strategy: CalibrationResult}``, all with known real parameters.
    path : str or Path
        Output file (its suffix sets the format).

    Returns
    -------
    Path
        The file written.
    """
    results = dict(results)
    if not results:
        raise DataError("no calibration results to plot")
    first = next(iter(results.values()))
    if any(r.real is None for r in results.values()):
        raise DataError("parameter errors need the real parameters (a simulation)")
    nominal, real = first.nominal, first.real
    assert real is not None  # checked above, for the type checker
    names = list(nominal.names)
    units = _param_units(first)
    L = len(nominal.legs)
    fig = _figure(figsize=(max(6.0, 1.3 * len(names) + 2), 3.2 * L))
    axes = fig.subplots(L, 1, squeeze=False)[:, 0]
    series = [("before (nominal)", np.abs(real.array - nominal.array))]
    for name, res in results.items():
        series.append((f"after, {strategy_label(name)}", np.abs(real.array - res.parameters.array)))
    width = 0.8 / len(series)
    x = np.arange(len(names))
    floor = 1e-16
    for k, ax in enumerate(axes):
        for i, (label, err) in enumerate(series):
            ax.bar(x + (i - (len(series) - 1) / 2) * width, np.maximum(err[k], floor), width, label=label)
        ax.set_yscale("log")
        ax.set_xticks(x, [f"{n} [{u}]" for n, u in zip(names, units)])
        ax.set_ylabel("|real - estimated| (SI units)")
        ax.set_title(f"leg {nominal.legs[k]}")
        ax.grid(True, axis="y", which="major", alpha=0.3)
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{first.mechanism}: residual parameter errors (m, rad, 1)")
    return _save(fig, path)


def _param_units(result: CalibrationResult) -> list[str]:
    from ._registry import build_model

    try:
        return [p.unit for p in build_model(result.mechanism).spec.leg.parameters]
    except Exception:  # pragma: no cover - a mechanism built by hand, not registered
        return ["SI"] * len(result.nominal.names)


def plot_error_map(model: KinematicModel, result: CalibrationResult, path, n: int = 2500) -> Path:
    """Figure 4: local positioning error before and after calibration over the usable workspace.

    The error at each grid pose is the distance between the target and where the real mechanism
    goes when commanded by the nominal (before) or calibrated (after) inverse kinematics. The
    designed poses are drawn on the "after" panel (one marker per leg for divide and conquer,
    the common poses for the traditional method), with the boundary of a disc workspace. For a
    pose with more than two coordinates (e.g. a 6-DOF platform) the grid poses are drawn by
    their first two position coordinates, coloured by error.

    Parameters
    ----------
    model : KinematicModel
    result : CalibrationResult
        A calibration with known real parameters.
    path : str or Path
    n : int
        About how many grid poses to evaluate.

    Returns
    -------
    Path
    """
    from ._evaluation import position_columns, positioning_errors

    if result.real is None:
        raise DataError("an error map needs the real parameters (a simulation)")
    margin = result.options.get("margin") if result.options else None
    ws = model.workspace(margin)
    grid = np.asarray(ws.grid(n), float)
    before = positioning_errors(model, grid, result.nominal, result.real)["position"]
    after = positioning_errors(model, grid, result.parameters, result.real)["position"]
    cols = position_columns(model)
    if cols.size < 2:
        cols = np.arange(min(2, model.n_pose))
    cx, cy = int(cols[0]), int(cols[1])
    xname, yname = model.pose_names[cx], model.pose_names[cy]
    planar = model.n_pose == 2
    desc = ws.describe()
    fig = _figure(figsize=(11.0, 5.2))
    axes = fig.subplots(1, 2)
    for ax, err, label in ((axes[0], before, "before (nominal model)"), (axes[1], after, "after calibration")):
        scale, unit = _length_scale(err)
        v = err * scale
        if planar and len(grid) >= 3:
            art = ax.tricontourf(grid[:, cx], grid[:, cy], v, levels=20, cmap="viridis")
        else:
            art = ax.scatter(grid[:, cx], grid[:, cy], c=v, s=10, cmap="viridis")
        fig.colorbar(art, ax=ax, label=f"position error [{unit}]")
        if desc.get("type") == "disc":
            t = np.linspace(0, 2 * np.pi, 361)
            c, r = desc["center"], desc["radius"]
            ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), "k-", lw=1, label="usable workspace")
        rms, mx = float(np.sqrt(np.mean(err**2))), float(err.max())
        ax.set_title(f"{label}\nRMS {rms * scale:.3g} {unit}, max {mx * scale:.3g} {unit}", fontsize="medium")
        ax.set_xlabel(f"{xname} [m]")
        ax.set_ylabel(f"{yname} [m]")
        ax.set_aspect("equal", adjustable="datalim")
    ax = axes[1]
    markers = "o^sDvP*X"
    if not STRATEGIES.lookup(result.strategy).per_leg_designs:
        p = result.legs[0].poses
        ax.plot(p[:, cx], p[:, cy], "w.", mec="k", ms=8, ls="none", label=f"{len(p)} common poses")
    else:
        for i, lo in enumerate(result.legs):
            ax.plot(lo.poses[:, cx], lo.poses[:, cy], markers[i % len(markers)], mfc="w", mec="k", ms=6,
                    ls="none", label=f"poses of leg {lo.leg}")
    ax.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, frameon=False)
    where = "" if planar else f" (grid poses projected on {xname}, {yname})"
    fig.suptitle(f"{result.mechanism}, {strategy_label(result.strategy)}: "
                 f"local positioning error{where}")
    return _save(fig, path)


def plot_monte_carlo(mc_result: MonteCarloResult, path) -> Path:
    """Histograms of the workspace RMS positioning error after calibration, per strategy.

    Parameters
    ----------
    mc_result : MonteCarloResult
        Run with ``evaluate=True``.
    path : str or Path

    Returns
    -------
    Path
    """
    stats = {k: v for k, v in mc_result.statistics.items() if v.rms_after.size}
    if not stats:
        raise DataError("the Monte Carlo run recorded no workspace RMS (run it with evaluation)")
    allv = np.concatenate([s.rms_after for s in stats.values()])
    scale, unit = _length_scale(allv)
    bins = np.linspace(allv.min() * scale, allv.max() * scale, 31)
    fig = _figure(figsize=(7.0, 4.2))
    ax = fig.subplots()
    for name, st in stats.items():
        med = float(np.median(st.rms_after))
        ax.hist(st.rms_after * scale, bins=bins, alpha=0.55,
                label=f"{strategy_label(name)} (median {med * scale:.3g} {unit})")
    ax.set_xlabel(f"workspace RMS position error after calibration [{unit}]")
    ax.set_ylabel("trials")
    ax.legend(fontsize="small")
    ax.set_title(f"{mc_result.mechanism}: {mc_result.trials} Monte Carlo trials per strategy")
    return _save(fig, path)
