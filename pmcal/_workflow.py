"""The real-robot workflow: design a plan, identify from measured files, evaluate the result.

``design_plan`` designs the poses (and the joint commands reaching them) to measure on the real
mechanism; ``identify_measurements`` validates measurements read from a file and identifies
every leg (divide and conquer) or all legs stacked (traditional); ``evaluate_parameters``
predicts the positioning error a calibrated parameter covariance implies over the workspace
and checks held-out measurements. SI units (m, rad) throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._evaluation import predicted_errors
from ._identify import METHODS, IdentificationResult, identify
from ._measurements import COMMON, Measurements
from ._model import KinematicModel
from ._parameters import ParameterSet
from ._pipeline import STRATEGIES, CalibrationProtocol
from ._types import NoiseModel
from .exceptions import DataError, IdentifiabilityError, UnreachablePoseError, WorkspaceError

__all__ = [
    "CalibrationReport",
    "design_plan",
    "identify_measurements",
    "evaluate_parameters",
    "predicted_error_map",
    "validate_measurements",
    "CHECK_FRACTION",
]


CHECK_FRACTION = 0.5
"""Fraction of the workspace margin a measured pose outside the usable workspace must still keep."""


def _with_nominal(model: KinematicModel, nominal: ParameterSet | None) -> KinematicModel:
    """The model with another nominal parameter set (the original is untouched)."""
    return model if nominal is None else model.with_nominal(nominal)


def _where(meas: Measurements, row: int) -> str:
    if meas.lines is not None:
        return f"{meas.source}, line {int(meas.lines[row])}"
    return f"{meas.source}, row {row}"


def _pose_text(model: KinematicModel, pose: np.ndarray) -> str:
    return ", ".join(f"{c.name}={float(v)!r} {c.unit}" for c, v in zip(model.spec.pose, pose))


def design_plan(model: KinematicModel, *, strategy: str = "divide-and-conquer", poses_per_leg: int = 18,
                criterion: str = "O1", seed: int = 0, nominal: ParameterSet | None = None,
                margin: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Design the poses to measure and the joint commands that reach them.

    Parameters
    ----------
    model : KinematicModel
    strategy : {"divide-and-conquer", "traditional"}
        Per-leg designs (each pose tagged with its leg) or common poses for the stacked matrix.
    poses_per_leg : int
        Poses per leg; the traditional strategy designs ``poses_per_leg * n_legs`` common ones.
    criterion : {"O1", "I"}
    seed : int
    nominal : ParameterSet, optional
        The model to design with and command from (e.g. a previous calibration); default the
        plugin's nominal parameters.
    margin : float, optional
        Conditioning margin of the usable workspace.

    Returns
    -------
    poses : ndarray, shape (N, m)
    legs : ndarray of int, shape (N,)
        Leg index of each pose, -1 for common poses.
    commands : ndarray, shape (N, n_legs)
        Joint commands of the (given) nominal model at the poses.
    """
    work = _with_nominal(model, nominal)
    designed = CalibrationProtocol(work, strategy=strategy, poses_per_leg=poses_per_leg, criterion=criterion,
                                   margin=margin, seed=seed).design()
    if strategy == "traditional":
        poses = designed["common"]
        legs = np.full(poses.shape[0], COMMON)
    else:
        poses = np.vstack([designed[leg] for leg in model.legs])
        legs = np.concatenate([np.full(designed[leg].shape[0], k) for k, leg in enumerate(model.legs)])
    commands = work.inverse(poses, work.nominal)
    return poses, legs, commands


def _rows(meas: Measurements, strategy: str, pooled: bool, k: int) -> np.ndarray:
    if strategy == "traditional":
        return np.arange(len(meas))
    return meas.rows_for(k, pooled)


def validate_measurements(model: KinematicModel, measurements: Measurements, *, strategy: str = "divide-and-conquer",
                          pooled: bool = False, nominal: ParameterSet | None = None,
                          margin: float | None = None) -> None:
    """Check measurements before identifying: workspace, reach and pose counts.

    Parameters
    ----------
    model : KinematicModel
    measurements : Measurements
    strategy : {"divide-and-conquer", "traditional"}
    pooled : bool
    nominal : ParameterSet, optional
        The parameters every leg must reach the poses with; default the plugin's nominal ones.
    margin : float, optional
        Conditioning margin of the usable workspace (``model.workspace(margin)``, default
        the plugin's) the measured poses must lie in. The real mechanism reaches poses off the
        designed ones by its own errors, so poses designed on the border of the usable
        workspace are measured slightly outside it; a pose outside it is still accepted when
        every leg reaches it in the working and assembly modes with a conditioning index of at
        least ``CHECK_FRACTION * margin``.

    Raises
    ------
    WorkspaceError
        A pose outside the usable workspace (naming the file line and the pose).
    UnreachablePoseError
        A pose some leg cannot reach with the nominal parameters (naming the line and the leg).
    DataError
        A leg with fewer poses than parameters, or a bad strategy.
    """
    if strategy not in STRATEGIES:
        raise DataError(f"unknown strategy {strategy!r}; choose one of {list(STRATEGIES)}")
    if pooled and strategy != "divide-and-conquer":
        raise DataError("pooling is an option of the divide-and-conquer strategy only")
    if measurements.poses.shape[1] != model.n_pose or measurements.joints.shape[1] != model.n_legs:
        raise DataError(
            f"{measurements.source}: measurements have {measurements.poses.shape[1]} pose coordinates and "
            f"{measurements.joints.shape[1]} joint readings; {model.name} needs {model.n_pose} and {model.n_legs}"
        )
    initial = nominal if nominal is not None else model.nominal
    margin = model.spec.default_margin if margin is None else float(margin)
    ws = model.workspace(margin)
    inside = np.asarray(ws.contains(measurements.poses), bool)
    if not inside.all():
        # tolerance: measured poses scatter around designed ones by the real mechanism's errors
        ref = model.spec.home if model.spec.home is not None else ws.sample(1, np.random.default_rng(0))[0]
        out = np.flatnonzero(~inside)
        inside[out] = model.usable(measurements.poses[out], initial, CHECK_FRACTION * margin, reference=ref)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        raise WorkspaceError(
            f"{_where(measurements, i)}: pose ({_pose_text(model, measurements.poses[i])}) lies outside the usable "
            f"workspace {ws.describe()} (SI units) and is not usable with conditioning margin "
            f"{CHECK_FRACTION * margin:g} either ({int((~inside).sum())} such pose(s))"
        )
    for k, leg in enumerate(model.legs):
        try:
            model.inverse_leg(k, measurements.poses, initial.array[k])
        except UnreachablePoseError as exc:
            i = int(exc.indices[0])
            raise UnreachablePoseError(
                f"{_where(measurements, i)}: leg {leg!r} of {model.name} cannot reach pose "
                f"({_pose_text(model, measurements.poses[i])}) with the nominal parameters "
                f"({len(exc.indices)} such pose(s))",
                leg=leg, indices=exc.indices,
            ) from exc
    n = model.n_params
    for k, leg in enumerate(model.legs):
        count = len(_rows(measurements, strategy, pooled, k))
        if count < n:
            raise DataError(
                f"{measurements.source}: leg {leg!r} has {count} pose(s) (its own and common ones) but {n} "
                f"parameters {list(model.parameter_names)}; measure at least {n} (two to three times as many is "
                f"the rule of thumb)"
            )


@dataclass
class CalibrationReport:
    """The outcome of :func:`identify_measurements`.

    Attributes
    ----------
    mechanism, strategy, source : str
    results : dict of str to IdentificationResult
        Per leg (for the traditional strategy every leg maps to the one stacked result).
    indices : dict of str to int
        Position of each leg inside its result.
    rows : dict of str to ndarray
        Rows of the measurements each leg was identified from.
    parameters : ParameterSet
        The calibrated parameters.
    nominal : ParameterSet
        The starting parameters.
    covariance : ndarray, shape (n_legs * n_params,)*2
        Block diagonal across legs for divide and conquer.
    outliers : list of dict
        Probable outliers (whitened residual above 4): ``leg``, ``row``, ``line``, ``residual``.
    measurements : Measurements
    options : dict
    """

    mechanism: str
    strategy: str
    source: str
    results: dict[str, IdentificationResult]
    indices: dict[str, int]
    rows: dict[str, np.ndarray]
    parameters: ParameterSet
    nominal: ParameterSet
    covariance: np.ndarray
    outliers: list[dict[str, Any]]
    measurements: Measurements = field(repr=False)
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def std(self) -> np.ndarray:
        """Standard errors, shape ``(n_legs, n_params)``."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None)).reshape(self.parameters.array.shape)

    @property
    def success(self) -> bool:
        """Whether every identification converged."""
        return all(r.success for r in self.results.values())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (SI units); outliers are given by file line."""
        legs = []
        std = self.std
        for k, leg in enumerate(self.parameters.legs):
            res = self.results[leg]
            i = self.indices[leg]
            params = [
                {"name": name, "nominal": float(self.nominal.array[k, j]),
                 "estimated": float(self.parameters.array[k, j]), "std": float(std[k, j]),
                 **({"fixed": True} if name in res.fixed else {})}
                for j, name in enumerate(self.parameters.names)
            ]
            resid = res.residuals[:, i]
            legs.append({
                "leg": leg,
                "poses": int(len(self.rows[leg])),
                "converged": bool(res.success),
                "iterations": int(res.iterations),
                "status": res.status,
                "parameters": params,
                "identifiability": res.identifiability.as_dict(),
                "residual_rms": float(np.sqrt(np.mean(resid**2))),
                "chi2_dof": float(res.chi2_dof),
                "outliers": [o["line"] for o in self.outliers if o["leg"] == leg],
            })
        return {
            "strategy": self.strategy,
            "source": self.source,
            "poses_measured": int(len(self.measurements)),
            "options": dict(self.options),
            "legs": legs,
            "outliers": [dict(o) for o in self.outliers],
        }


def identify_measurements(model: KinematicModel, measurements: Measurements, *, strategy: str = "divide-and-conquer",
                          weighted: bool = False, pooled: bool = False, nominal: ParameterSet | None = None,
                          noise: NoiseModel | None = None, margin: float | None = None,
                          method: str = "gauss-newton") -> CalibrationReport:
    """Validate measured data, then identify every leg (or all legs stacked).

    Parameters
    ----------
    model : KinematicModel
    measurements : Measurements
        Typically from :func:`pmcal._io.read_measurements` (with file lines).
    strategy : {"divide-and-conquer", "traditional"}
        Divide and conquer identifies each leg from the rows whose ``leg`` is that leg or
        common; traditional identifies all legs at once from every row.
    weighted : bool
        Errors-in-variables weighted least squares.
    pooled : bool
        Divide and conquer only: every leg uses every row.
    nominal : ParameterSet, optional
        Starting parameters (e.g. a previous calibration); default the plugin's nominal ones.
    noise : NoiseModel, optional
        Stated measurement noise; default the mechanism's.
    margin : float, optional
        Conditioning margin of the usable workspace the poses must lie in (with the
        tolerance described in :func:`validate_measurements`); default the plugin's.
    method : {"gauss-newton", "levenberg-marquardt"}

    Raises
    ------
    WorkspaceError, UnreachablePoseError, DataError
        From :func:`validate_measurements`.
    IdentifiabilityError
        When the poses leave a parameter combination unobservable (named in the message).
    """
    if method not in METHODS:
        raise DataError(f"unknown identification method {method!r}; choose one of {list(METHODS)}")
    validate_measurements(model, measurements, strategy=strategy, pooled=pooled, nominal=nominal, margin=margin)
    initial = nominal if nominal is not None else model.nominal
    src = measurements.source
    L, n = model.n_legs, model.n_params

    def run(legs: list[int], rows: np.ndarray) -> IdentificationResult:
        try:
            return identify(model, legs, measurements.poses[rows], measurements.joints[np.ix_(rows, legs)],
                            initial.array[legs], method=method, weighted=weighted, noise=noise)
        except IdentifiabilityError as exc:
            raise IdentifiabilityError(f"{src}: {exc}", report=exc.report) from exc
        except UnreachablePoseError as exc:
            where = ""
            if exc.indices is not None and len(exc.indices):
                where = f", {_where(measurements, int(rows[int(exc.indices[0])]))}"
            raise UnreachablePoseError(f"{src}{where}: during identification: {exc}", leg=exc.leg,
                                       indices=exc.indices) from exc

    results: dict[str, IdentificationResult] = {}
    indices: dict[str, int] = {}
    rows_of: dict[str, np.ndarray] = {}
    outliers: list[dict[str, Any]] = []
    if strategy == "traditional":
        rows = np.arange(len(measurements))
        res = run(list(range(L)), rows)
        values = res.x.reshape(L, n)
        cov = res.cov
        for k, leg in enumerate(model.legs):
            results[leg], indices[leg], rows_of[leg] = res, k, rows
        for r in res.outliers:
            worst = int(np.argmax(np.abs(res.residuals[r])))
            outliers.append(_outlier(measurements, model.legs[worst], int(rows[r]), float(res.residuals[r, worst])))
    else:
        values = np.empty((L, n))
        cov = np.zeros((L * n, L * n))
        for k, leg in enumerate(model.legs):
            rows = measurements.rows_for(k, pooled)
            res = run([k], rows)
            results[leg], indices[leg], rows_of[leg] = res, 0, rows
            values[k] = res.x
            cov[k * n : (k + 1) * n, k * n : (k + 1) * n] = res.cov
            for r in res.outliers:
                outliers.append(_outlier(measurements, leg, int(rows[r]), float(res.residuals[r, 0])))
    params = ParameterSet(model.legs, model.parameter_names, values)
    options = {"strategy": strategy, "weighted": weighted, "pooled": pooled, "method": method,
               "margin": model.spec.default_margin if margin is None else float(margin),
               "noise": {"pose": (noise or model.spec.noise).pose, "joint": (noise or model.spec.noise).joint}}
    return CalibrationReport(model.name, strategy, src, results, indices, rows_of, params, initial, cov,
                             outliers, measurements, options)


def _outlier(meas: Measurements, leg: str, row: int, residual: float) -> dict[str, Any]:
    return {"leg": leg, "row": row, "line": None if meas.lines is None else int(meas.lines[row]),
            "residual": residual}


def predicted_error_map(model: KinematicModel, params: ParameterSet, cov, *, margin: float | None = None,
                        n: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """Expected RMS positioning error (m) over the workspace grid for a parameter covariance.

    Returns
    -------
    grid : ndarray, shape (N, m)
    errors : ndarray, shape (N,)
    """
    cov = np.asarray(cov, float)
    size = model.n_legs * model.n_params
    if cov.shape != (size, size):
        raise DataError(f"covariance has shape {cov.shape}, expected {(size, size)}")
    grid = model.workspace(margin).grid(n)
    return grid, predicted_errors(model, params, cov, grid)


def evaluate_parameters(model: KinematicModel, params: ParameterSet, cov=None, *,
                        measurements: Measurements | None = None, margin: float | None = None,
                        n: int = 500) -> dict[str, Any]:
    """Evaluate calibrated parameters: predicted error over the workspace, held-out residuals.

    Parameters
    ----------
    model : KinematicModel
    params : ParameterSet
        Calibrated parameters.
    cov : array_like, optional
        Their covariance; without it no error is predicted.
    measurements : Measurements, optional
        Held-out measurements: their joint-space residuals ``q_hat - g(r_hat, params)`` are
        reported (every leg's reading at every pose), with the nominal model's for comparison.
    margin : float, optional
    n : int
        About how many workspace grid points.

    Returns
    -------
    dict
        ``predicted`` (``rms``, ``max`` in m, ``points``) or None; ``held_out`` (``rms``,
        ``max``, ``nominal_rms``, ``poses``, ``legs`` per leg) or None.
    """
    out: dict[str, Any] = {"mechanism": model.name, "units": "SI (m, rad)", "predicted": None, "held_out": None}
    if cov is not None:
        grid, err = predicted_error_map(model, params, cov, margin=margin, n=n)
        out["predicted"] = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(err.max()),
                            "mean": float(err.mean()), "points": int(len(grid)), "unit": "m",
                            "workspace": model.workspace(margin).describe()}
    if measurements is not None:
        def residuals(p: ParameterSet, label: str) -> np.ndarray:
            try:
                return measurements.joints - model.inverse(measurements.poses, p)
            except UnreachablePoseError as exc:
                i = int(exc.indices[0])
                raise UnreachablePoseError(
                    f"{_where(measurements, i)}: leg {exc.leg!r} cannot reach pose "
                    f"({_pose_text(model, measurements.poses[i])}) with the {label} parameters",
                    leg=exc.leg, indices=exc.indices,
                ) from exc

        e = residuals(params, "calibrated")
        e0 = residuals(model.nominal, "nominal")
        unit = model.spec.leg.joint.unit
        legs = [{"leg": leg, "rms": float(np.sqrt(np.mean(e[:, k] ** 2))), "max": float(np.abs(e[:, k]).max()),
                 "nominal_rms": float(np.sqrt(np.mean(e0[:, k] ** 2))), "unit": unit}
                for k, leg in enumerate(model.legs)]
        worst = np.unravel_index(int(np.argmax(np.abs(e))), e.shape)
        out["held_out"] = {
            "source": measurements.source, "poses": int(len(measurements)),
            "rms": float(np.sqrt(np.mean(e**2))), "max": float(np.abs(e).max()),
            "nominal_rms": float(np.sqrt(np.mean(e0**2))), "unit": unit,
            "worst_line": None if measurements.lines is None else int(measurements.lines[worst[0]]),
            "legs": legs,
        }
    return out

