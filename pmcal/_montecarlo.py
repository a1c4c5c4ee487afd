"""Monte Carlo comparison of calibration strategies at equal numbers of measured poses.

The poses are designed once per strategy (the design depends only on the nominal model); each
trial draws fresh measurement noise (and, optionally, fresh real parameters), identifies, and
records the parameter errors, the reported standard errors, the Cramér-Rao bound and,
optionally, the workspace RMS positioning error after calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._evaluation import orientation_columns, position_columns, positioning_errors
from ._identify import identify, identify_batch
from ._measurements import COMMON
from ._model import KinematicModel
from ._parameters import ParameterSet
from ._pipeline import STRATEGIES, CalibrationProtocol, SerialExecutor, _stream
from ._progress import Progress
from ._simulation import VirtualMechanism, disturbed_parameters
from ._types import NoiseModel
from .exceptions import DataError

__all__ = ["MonteCarloResult", "StrategyStatistics", "monte_carlo"]


@dataclass
class StrategyStatistics:
    """Monte Carlo statistics of one strategy.

    Attributes
    ----------
    strategy : str
    errors : ndarray, shape (trials, n_legs, n_params)
        Estimated minus real parameters.
    reported_std : ndarray, shape (trials, n_legs, n_params)
        Standard errors each trial reported.
    crb_std : ndarray, shape (n_legs, n_params)
        Square root of the Cramér-Rao bound's diagonal (at the first trial's real parameters).
    rms_after : ndarray, shape (trials,) or empty
        Workspace RMS positioning error after calibration (m).
    converged : ndarray of bool, shape (trials,)
    measured_poses : int
    rms_orientation_after : ndarray, shape (trials,) or empty
        Workspace RMS orientation error after calibration (rad), for poses with angles.
    """

    strategy: str
    errors: np.ndarray
    reported_std: np.ndarray
    crb_std: np.ndarray
    rms_after: np.ndarray
    converged: np.ndarray
    measured_poses: int
    rms_orientation_after: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def error_std(self) -> np.ndarray:
        """Standard deviation of the errors over trials, (n_legs, n_params)."""
        return self.errors.std(axis=0, ddof=1)

    @property
    def error_mean(self) -> np.ndarray:
        """Mean of the errors over trials (the bias), (n_legs, n_params)."""
        return self.errors.mean(axis=0)

    @property
    def bias_z(self) -> np.ndarray:
        """Mean error over its standard error ``std / sqrt(trials)``, (n_legs, n_params).

        About standard normal for an unbiased estimator; a large ``|z|`` is a systematic error
        (measurements inconsistent with the model, or a biased estimator at this noise level).
        """
        t = self.errors.shape[0]
        with np.errstate(all="ignore"):
            return self.error_mean / (self.error_std / np.sqrt(t))

    @property
    def predicted_std(self) -> np.ndarray:
        """Median reported standard error over trials, (n_legs, n_params)."""
        return np.median(self.reported_std, axis=0)


@dataclass
class MonteCarloResult:
    """Statistics per strategy, and the settings of the study."""

    mechanism: str
    trials: int
    seed: int
    statistics: dict[str, StrategyStatistics]
    parameter_names: tuple[str, ...]
    legs: tuple[str, ...]
    settings: dict = field(default_factory=dict)
    fixed: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """JSON-ready summary."""
        out = {"mechanism": self.mechanism, "trials": self.trials, "seed": self.seed,
               "settings": self.settings, "strategies": {}}
        for name, st in self.statistics.items():
            legs = []
            for k, leg in enumerate(self.legs):
                params = []
                for j, p in enumerate(self.parameter_names):
                    e = st.errors[:, k, j]
                    if p in self.fixed:  # held at its nominal value: the error is the nominal's, no spread
                        params.append({"name": p, "fixed": True, "error_mean": float(st.error_mean[k, j])})
                        continue
                    params.append({
                        "name": p,
                        "error_median": float(np.median(e)),
                        "error_mean": float(st.error_mean[k, j]),
                        "bias_z": float(st.bias_z[k, j]),
                        "error_std": float(st.error_std[k, j]),
                        "predicted_std": float(st.predicted_std[k, j]),
                        "crb": float(st.crb_std[k, j]),
                        "std_over_predicted": float(st.error_std[k, j] / st.predicted_std[k, j]),
                        "std_over_crb": float(st.error_std[k, j] / st.crb_std[k, j]),
                    })
                legs.append({"leg": leg, "parameters": params})
            entry = {"legs": legs, "converged": int(st.converged.sum()), "measured_poses": st.measured_poses}
            if st.rms_after.size:
                entry["rms_after"] = {"median": float(np.median(st.rms_after)),
                                      "p95": float(np.percentile(st.rms_after, 95)),
                                      "mean": float(st.rms_after.mean()), "unit": "m"}
            if st.rms_orientation_after.size:
                r = st.rms_orientation_after
                entry["rms_orientation_after"] = {"median": float(np.median(r)), "p95": float(np.percentile(r, 95)),
                                                  "mean": float(r.mean()), "unit": "rad"}
            out["strategies"][name] = entry
        return out


def _trial(model: KinematicModel, designs: dict, t: int, cfg: dict, grid) -> dict:
    """One Monte Carlo trial of every strategy; its randomness comes from (seed, t) alone."""
    L, n = model.n_legs, model.n_params
    seed, noise, weighted, pooled = cfg["seed"], cfg["noise"], cfg["weighted"], cfg["pooled"]
    truth = disturbed_parameters(model, cfg["real_sigma"], _stream(seed, 5, t)) if cfg["real_sigma"] else cfg["real"]
    sim = VirtualMechanism(model, truth, noise)
    out = {}
    for s in cfg["strategies"]:
        si = STRATEGIES.index(s)  # the noise stream depends on the strategy, not on its position
        est, std, crb = np.empty((L, n)), np.empty((L, n)), np.empty((L, n))
        ok = True
        if s == "traditional":
            poses = designs[s]["common"]
            meas = sim.measure(poses, np.full(len(poses), COMMON), _stream(seed, 6, t, si))
            res = identify(model, range(L), meas.poses, meas.joints, model.nominal.array,
                           method=cfg["method"], weighted=weighted, noise=noise)
            est[:], std[:] = res.x.reshape(L, n), res.std.reshape(L, n)
            crb[:] = np.sqrt(np.diag(res.crb)).reshape(L, n)
            ok = res.success
        else:
            parts = [sim.measure(designs[s][leg], np.full(len(designs[s][leg]), k), _stream(seed, 6, t, si, k))
                     for k, leg in enumerate(model.legs)]
            for k in range(L):
                if pooled:
                    P = np.vstack([p.poses for p in parts])
                    Q = np.vstack([p.joints for p in parts])[:, [k]]
                else:
                    P, Q = parts[k].poses, parts[k].joints[:, [k]]
                res = identify(model, [k], P, Q, model.nominal.array[[k]], method=cfg["method"],
                               weighted=weighted, noise=noise)
                est[k], std[k], crb[k] = res.x, res.std, np.sqrt(np.diag(res.crb))
                ok &= res.success
        rms = rot = np.nan
        if grid is not None:
            calib = ParameterSet(model.legs, model.parameter_names, est)
            errs = positioning_errors(model, grid, calib, truth)
            rms = float(np.sqrt(np.mean(errs["position"] ** 2)))
            if "orientation" in errs:
                rot = float(np.sqrt(np.mean(errs["orientation"] ** 2)))
        out[s] = (est - truth.array, std, crb, ok, rms, rot)
    return out


def _chunk(model: KinematicModel, designs: dict, trials: range, cfg: dict, grid) -> list[dict]:
    """Several trials in one task, vectorized across trials where the mathematics allows.

    Every trial's measurements are drawn exactly as in :func:`_trial` (same streams); the
    per-leg Gauss-Newton runs of all trials are solved together by
    :func:`~pmcal._identify.identify_batch`. The traditional method's ordinary least
    squares is block diagonal across legs (paper-notes 4), so its stacked solution is the
    per-leg solution on the common poses; its Cramér-Rao bound, which couples the legs through
    the shared pose noise, and the weighted traditional estimator are computed stacked.
    """
    trials = list(trials)
    if len(trials) == 1:
        return [_trial(model, designs, trials[0], cfg, grid)]
    L, n = model.n_legs, model.n_params
    seed, noise, weighted, pooled = cfg["seed"], cfg["noise"], cfg["weighted"], cfg["pooled"]
    truths = [disturbed_parameters(model, cfg["real_sigma"], _stream(seed, 5, t)) if cfg["real_sigma"] else cfg["real"]
              for t in trials]
    T = len(trials)
    rows: list[dict] = [{} for _ in trials]
    for s in cfg["strategies"]:
        si = STRATEGIES.index(s)  # the noise stream depends on the strategy, not on its position
        if s == "traditional" and weighted:
            for i, t in enumerate(trials):
                rows[i][s] = _trial(model, designs, t, {**cfg, "strategies": (s,)}, grid)[s]
            continue
        est, std = np.empty((T, L, n)), np.empty((T, L, n))
        ok = np.ones(T, bool)
        crb = np.empty((L, n))
        if s == "traditional":
            poses = designs[s]["common"]
            meas = [VirtualMechanism(model, tr, noise).measure(poses, np.full(len(poses), COMMON), _stream(seed, 6, t, si))
                    for tr, t in zip(truths, trials)]
            P = np.stack([m_.poses for m_ in meas])
            for k in range(L):
                res = identify_batch(model, k, P, np.stack([m_.joints[:, k] for m_ in meas]), model.nominal.array[k],
                                     noise=noise)
                est[:, k], std[:, k], ok = res["x"], res["std"], ok & res["success"]
            first = identify(model, range(L), meas[0].poses, meas[0].joints, est[0], noise=noise, max_iter=1)
            crb[:] = np.sqrt(np.diag(first.crb)).reshape(L, n)
        else:
            parts = [[VirtualMechanism(model, tr, noise).measure(designs[s][leg], np.full(len(designs[s][leg]), k),
                                                                 _stream(seed, 6, t, si, k))
                      for k, leg in enumerate(model.legs)] for tr, t in zip(truths, trials)]
            for k in range(L):
                if pooled:
                    P = np.stack([np.vstack([p.poses for p in tp]) for tp in parts])
                    Q = np.stack([np.vstack([p.joints for p in tp])[:, k] for tp in parts])
                else:
                    P = np.stack([tp[k].poses for tp in parts])
                    Q = np.stack([tp[k].joints[:, k] for tp in parts])
                res = identify_batch(model, k, P, Q, model.nominal.array[k], weighted=weighted, noise=noise)
                est[:, k], std[:, k], ok = res["x"], res["std"], ok & res["success"]
                crb[k] = np.sqrt(np.diag(res["crb"][0]))
        rms = np.full(T, np.nan)
        rot = np.full(T, np.nan)
        if grid is not None:
            G = len(grid)
            targets = np.tile(grid, (T, 1))
            q = np.column_stack([model.inverse_leg(k, targets, np.repeat(est[:, k], G, axis=0)) for k in range(L)])
            if cfg["real_sigma"]:
                reached = np.vstack([model.forward(q[i * G : (i + 1) * G], truths[i], seed=grid) for i in range(T)])
            else:
                reached = model.forward(q, truths[0], seed=targets)
            d = np.linalg.norm((reached - targets)[:, position_columns(model)], axis=1).reshape(T, G)
            rms = np.sqrt(np.mean(d**2, axis=1))
            if orientation_columns(model).size:
                a = np.linalg.norm((reached - targets)[:, orientation_columns(model)], axis=1).reshape(T, G)
                rot = np.sqrt(np.mean(a**2, axis=1))
        for i in range(T):
            rows[i][s] = (est[i] - truths[i].array, std[i], crb, bool(ok[i]), float(rms[i]), float(rot[i]))
    return rows


def monte_carlo(model: KinematicModel, *, trials: int = 100, seed: int = 0,
                strategies: tuple[str, ...] = STRATEGIES, poses_per_leg: int = 18, noise: NoiseModel | None = None,
                real: ParameterSet | None = None, real_sigma: float | None = None, weighted: bool = False,
                pooled: bool = False, criterion: str = "O1", margin: float | None = None,
                method: str = "gauss-newton", evaluate: bool = True, n_grid: int = 400,
                n_candidates: int = 2000, executor=None, chunk_size: int | None = None,
                progress: bool = False) -> MonteCarloResult:
    """Run ``trials`` calibrations per strategy with fresh noise.

    Parameters
    ----------
    model : KinematicModel
    trials : int
    seed : int
    strategies : tuple of str
    poses_per_leg : int
        Both strategies measure ``poses_per_leg * n_legs`` poses.
    noise : NoiseModel, optional
        True (and stated) noise; default the mechanism's.
    real : ParameterSet, optional
        Fixed real parameters; default the plugin's embedded ones.
    real_sigma : float, optional
        If given, every trial draws fresh real parameters: nominal plus this disturbance.
    weighted, pooled, criterion, margin, method, n_candidates
        As in :class:`~pmcal._pipeline.CalibrationProtocol` (``pooled`` applies to divide and
        conquer only).
    evaluate : bool
        Compute the workspace RMS after calibration on ``n_grid`` points each trial.
    executor : concurrent.futures-style executor, optional
        Runs chunks of trials (default: serially, in this process). The numbers do not
        depend on it: trial ``t`` draws from the stream ``(seed, t)``.
    chunk_size : int, optional
        Trials per task (default 25), vectorized together; the same on every executor.
    progress : bool
        Draw a progress bar on standard error.
    """
    if int(trials) < 2:
        raise DataError(f"a Monte Carlo study needs at least 2 trials, got {trials}")
    noise = noise or model.spec.noise
    designs = {}
    for s in strategies:
        proto = CalibrationProtocol(model, strategy=s, poses_per_leg=poses_per_leg, criterion=criterion,
                                    pooled=pooled and s == "divide-and-conquer", weighted=weighted,
                                    margin=margin, n_candidates=n_candidates, noise=noise, seed=seed)
        designs[s] = proto.design()
    grid = proto.workspace.grid(n_grid) if evaluate else None
    cfg = {"seed": seed, "noise": noise, "weighted": weighted, "pooled": pooled, "method": method,
           "real_sigma": real_sigma, "real": real or model.default_real or model.nominal,
           "strategies": tuple(strategies)}
    # the chunks do not depend on the executor, so every executor computes the same arrays
    executor = executor or SerialExecutor()
    size = int(chunk_size or 25)
    chunks = [range(a, min(a + size, trials)) for a in range(0, trials, size)]
    bar = Progress(trials, "monte carlo", enabled=progress)
    futures = [executor.submit(_chunk, model, designs, c, cfg, grid) for c in chunks]
    rows: list[dict] = []
    for c, fut in zip(chunks, futures):  # gathered in trial order whatever finishes first
        rows.extend(fut.result())
        bar.update(len(c))
    bar.close()
    out = {}
    for s in strategies:
        err = np.stack([r[s][0] for r in rows])
        std = np.stack([r[s][1] for r in rows])
        conv = np.array([r[s][3] for r in rows])
        rms = np.array([r[s][4] for r in rows]) if evaluate else np.empty(0)
        rot = np.array([r[s][5] for r in rows]) if evaluate and orientation_columns(model).size else np.empty(0)
        n_poses = sum(len(v) for v in designs[s].values())
        out[s] = StrategyStatistics(s, err, std, rows[0][s][2], rms, conv, n_poses, rot)
    settings = {"poses_per_leg": poses_per_leg, "weighted": weighted, "pooled": pooled, "criterion": criterion,
                "method": method, "noise": {"pose": noise.pose, "joint": noise.joint}, "real_sigma": real_sigma,
                "grid_points": 0 if grid is None else int(len(grid))}
    return MonteCarloResult(model.name, trials, seed, out, model.parameter_names, model.legs, settings,
                            tuple(model.fixed))
