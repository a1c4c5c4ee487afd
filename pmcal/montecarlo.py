"""Monte Carlo comparison of calibration strategies at equal numbers of measured poses.

The poses are designed once per strategy (the design depends only on the nominal model); each
trial draws fresh measurement noise (and, optionally, fresh real parameters), identifies, and
records the parameter errors, the reported standard errors, the Cramér-Rao bound and,
optionally, the workspace RMS positioning error after calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._progress import Progress
from .evaluation import positioning_errors
from .identification import identify
from .measurements import COMMON
from .model import KinematicModel
from .parameters import ParameterSet
from .protocol import STRATEGIES, CalibrationProtocol, _stream
from .simulation import VirtualMechanism, disturbed_parameters
from .types import NoiseModel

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
    """

    strategy: str
    errors: np.ndarray
    reported_std: np.ndarray
    crb_std: np.ndarray
    rms_after: np.ndarray
    converged: np.ndarray
    measured_poses: int

    @property
    def error_std(self) -> np.ndarray:
        """Standard deviation of the errors over trials, (n_legs, n_params)."""
        return self.errors.std(axis=0, ddof=1)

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
                    params.append({
                        "name": p,
                        "error_median": float(np.median(e)),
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
                                      "mean": float(st.rms_after.mean())}
            out["strategies"][name] = entry
        return out


def monte_carlo(model: KinematicModel, *, trials: int = 100, seed: int = 0,
                strategies: tuple[str, ...] = STRATEGIES, poses_per_leg: int = 18, noise: NoiseModel | None = None,
                real: ParameterSet | None = None, real_sigma: float | None = None, weighted: bool = False,
                pooled: bool = False, criterion: str = "O1", margin: float | None = None,
                evaluate: bool = True, n_grid: int = 400, n_candidates: int = 2000,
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
    weighted, pooled, criterion, margin, n_candidates
        As in :class:`~pmcal.protocol.CalibrationProtocol` (``pooled`` applies to divide and
        conquer only).
    evaluate : bool
        Compute the workspace RMS after calibration on ``n_grid`` points each trial.
    progress : bool
        Draw a progress bar on standard error.
    """
    noise = noise or model.spec.noise
    fixed_real = real or model.default_real or model.nominal
    L, n = model.n_legs, model.n_params
    designs = {}
    for s in strategies:
        proto = CalibrationProtocol(model, strategy=s, poses_per_leg=poses_per_leg, criterion=criterion,
                                    pooled=pooled and s == "divide-and-conquer", weighted=weighted,
                                    margin=margin, n_candidates=n_candidates, noise=noise, seed=seed)
        designs[s] = proto.design()
    grid = proto.workspace.grid(n_grid) if evaluate else None
    stats = {s: {"err": np.empty((trials, L, n)), "std": np.empty((trials, L, n)), "crb": None,
                 "rms": [], "conv": np.zeros(trials, bool)} for s in strategies}
    bar = Progress(trials * len(strategies), "monte carlo", enabled=progress)
    for t in range(trials):
        truth = disturbed_parameters(model, real_sigma, _stream(seed, 5, t)) if real_sigma else fixed_real
        sim = VirtualMechanism(model, truth, noise)
        for si, s in enumerate(strategies):
            est = np.empty((L, n))
            std = np.empty((L, n))
            crb = np.empty((L, n))
            ok = True
            if s == "traditional":
                poses = designs[s]["common"]
                meas = sim.measure(poses, np.full(len(poses), COMMON), _stream(seed, 6, t, si))
                res = identify(model, range(L), meas.poses, meas.joints, model.nominal.array,
                               weighted=weighted, noise=noise)
                est[:] = res.x.reshape(L, n)
                std[:] = res.std.reshape(L, n)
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
                    res = identify(model, [k], P, Q, model.nominal.array[[k]], weighted=weighted, noise=noise)
                    est[k], std[k], crb[k] = res.x, res.std, np.sqrt(np.diag(res.crb))
                    ok &= res.success
            st = stats[s]
            st["err"][t] = est - truth.array
            st["std"][t] = std
            st["conv"][t] = ok
            if st["crb"] is None:
                st["crb"] = crb
            if evaluate:
                calib = ParameterSet(model.legs, model.parameter_names, est)
                e = positioning_errors(model, grid, calib, truth)["position"]
                st["rms"].append(float(np.sqrt(np.mean(e**2))))
            bar.update()
    bar.close()
    out = {}
    for s in strategies:
        st = stats[s]
        n_poses = sum(len(v) for v in designs[s].values())
        out[s] = StrategyStatistics(s, st["err"], st["std"], st["crb"], np.asarray(st["rms"]), st["conv"], n_poses)
    settings = {"poses_per_leg": poses_per_leg, "weighted": weighted, "pooled": pooled, "criterion": criterion,
                "noise": {"pose": noise.pose, "joint": noise.joint}, "real_sigma": real_sigma,
                "grid_points": 0 if grid is None else int(len(grid))}
    return MonteCarloResult(model.name, trials, seed, out, model.parameter_names, model.legs, settings)
