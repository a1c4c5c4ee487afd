"""The divide-and-conquer calibration protocol (Figure 1 of the paper) as a task graph.

Per leg: **design** the poses that make its parameters observable, **measure** pose and joint
there, **identify** its parameters, **update** the model; **evaluate** after all legs. The
``traditional`` strategy designs common poses for the stacked identification matrix of all
legs and identifies everything at once. Both run on the same mechanism, noise model and number
of measured poses (``poses_per_leg * n_legs``).

The protocol is a networkx DiGraph, executed in a deterministic order
(``networkx.lexicographical_topological_sort``) through a concurrent.futures-style executor;
each task draws its random numbers from its own seed stream, so the result does not depend on
the executor or the order in which independent tasks finish.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np

from ._design import DesignResult, exchange_design, observability_indices
from ._evaluation import accuracy, prediction_matrix
from ._identify import IdentificationResult, identifiability, identify
from ._measurements import COMMON, Measurements, MeasurementSource
from ._model import KinematicModel
from ._parameters import ParameterSet
from ._types import NoiseModel
from .exceptions import DataError, IdentifiabilityError

__all__ = ["CalibrationProtocol", "CalibrationResult", "LegOutcome", "SerialExecutor", "STRATEGIES", "CRITERIA"]

STRATEGIES = ("divide-and-conquer", "traditional")
CRITERIA = ("O1", "I")


class SerialExecutor:
    """The default executor: runs each task when it is submitted (concurrent.futures API)."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        """Run ``fn(*args, **kwargs)`` now; return a completed future."""
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller through the future
            fut.set_exception(exc)
        return fut


def _stream(seed: int, *key: int) -> int:
    """An independent 63-bit seed for one task, derived from the run's seed."""
    return int(np.random.SeedSequence([int(seed), *key]).generate_state(2, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class LegOutcome:
    """One leg's part of a calibration.

    Attributes
    ----------
    leg : str
    poses : ndarray
        The poses designed for this leg (for the traditional strategy, the common poses).
    observability : dict
        O1..O5 of the leg's identification matrix at its designed poses (nominal model).
    identification : IdentificationResult
        For the traditional strategy, the stacked result shared by every leg.
    index : int
        Position of the leg within ``identification`` (0 for divide and conquer).
    """

    leg: str
    poses: np.ndarray
    observability: dict[str, float]
    identification: IdentificationResult
    index: int = 0

    @property
    def estimate(self) -> np.ndarray:
        """The leg's identified parameters."""
        return self.identification.leg_values(self.index)

    @property
    def std(self) -> np.ndarray:
        """Their standard errors."""
        n = self.estimate.size
        return self.identification.std[self.index * n : (self.index + 1) * n]

    @property
    def crb_std(self) -> np.ndarray:
        """Square roots of the Cramér-Rao bound's diagonal for this leg."""
        n = self.estimate.size
        return np.sqrt(np.diag(self.identification.crb))[self.index * n : (self.index + 1) * n]


@dataclass
class CalibrationResult:
    """What a calibration run produced.

    Attributes
    ----------
    mechanism, strategy : str
    seed : int
    parameters : ParameterSet
        The updated (identified) model; the nominal set is left untouched.
    nominal : ParameterSet
    real : ParameterSet or None
        The truth, when known (simulation).
    legs : list of LegOutcome
    measurements : Measurements
    measured_numbers : int
        How many numbers were measured (pose coordinates and joint readings used).
    accuracy : dict or None
        Workspace accuracy before and after (m), when the truth is known.
    workspace : dict
        The usable workspace's description.
    cost : dict
        Table 3: regressor shapes, inversion cost ``sum(n^3)`` and measurement count.
    graph : networkx.DiGraph
        The task graph that was run.
    """

    mechanism: str
    strategy: str
    seed: int
    parameters: ParameterSet
    nominal: ParameterSet
    real: ParameterSet | None
    legs: list[LegOutcome]
    measurements: Measurements
    measured_numbers: int
    accuracy: dict | None
    workspace: dict
    cost: dict
    graph: nx.DiGraph = field(repr=False)
    options: dict = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (SI units)."""
        legs = []
        for lo in self.legs:
            k = self.nominal.leg_index(lo.leg)
            params = []
            for j, name in enumerate(self.nominal.names):
                entry = {"name": name, "nominal": float(self.nominal.array[k, j])}
                if self.real is not None:
                    entry["real"] = float(self.real.array[k, j])
                entry["estimated"] = float(lo.estimate[j])
                entry["std"] = float(lo.std[j])
                entry["crb"] = float(lo.crb_std[j])
                if name in lo.identification.fixed:
                    entry["fixed"] = True
                params.append(entry)
            ident = lo.identification
            legs.append({
                "leg": lo.leg,
                "poses": int(lo.poses.shape[0]),
                "converged": bool(ident.success),
                "iterations": int(ident.iterations),
                "status": ident.status,
                "observability": {k2: float(v) for k2, v in lo.observability.items()},
                "identifiability": ident.identifiability.as_dict(),
                "residual_rms": float(np.sqrt(np.mean(ident.residuals**2))),
                "chi2_dof": ident.chi2_dof,
                "parameters": params,
            })
        return {
            "strategy": self.strategy,
            "legs": legs,
            "accuracy": self.accuracy,
            "measurements": self.measured_numbers,
            "poses_measured": int(len(self.measurements)),
            "cost": self.cost,
        }


class CalibrationProtocol:
    """Calibrate a mechanism by divide and conquer (the paper) or by the traditional method.

    Parameters
    ----------
    model : KinematicModel
    strategy : {"divide-and-conquer", "traditional"}
    poses_per_leg : int
        Poses designed per leg; the traditional strategy designs ``poses_per_leg * n_legs``
        common poses, so both measure the same number of poses.
    criterion : {"O1", "I"}
        Pose-design criterion: the paper's observability index O1 (D-optimal), or the
        predicted positioning error averaged over the workspace (I-optimal).
    pooled : bool
        Divide and conquer only: every leg uses every measured pose (all encoders are read at
        every pose), not only the poses designed for it.
    weighted : bool
        Errors-in-variables weighted (generalised) least squares instead of ordinary.
    method : {"gauss-newton", "levenberg-marquardt"}
    margin : float, optional
        Conditioning margin of the usable workspace; default the plugin's.
    n_candidates : int
        Size of the candidate pool drawn in the workspace.
    n_starts : int
        Random starts of the exchange algorithm.
    n_grid : int
        Evaluation points over the workspace.
    noise : NoiseModel, optional
        Stated noise for weighting and covariances; default the mechanism's.
    seed : int
        Seed of every random draw.
    executor : concurrent.futures.Executor-like, optional
        Runs the tasks; default :class:`SerialExecutor`.
    """

    def __init__(self, model: KinematicModel, *, strategy: str = "divide-and-conquer", poses_per_leg: int = 18,
                 criterion: str = "O1", pooled: bool = False, weighted: bool = False,
                 method: str = "gauss-newton", margin: float | None = None, n_candidates: int = 2000,
                 n_starts: int = 4, n_grid: int = 2000, noise: NoiseModel | None = None, seed: int = 0,
                 executor=None):
        if strategy not in STRATEGIES:
            raise DataError(f"unknown strategy {strategy!r}; choose one of {list(STRATEGIES)}")
        if criterion not in CRITERIA:
            raise DataError(f"unknown design criterion {criterion!r}; choose one of {list(CRITERIA)}")
        if pooled and strategy != "divide-and-conquer":
            raise DataError("pooling is an option of the divide-and-conquer strategy only")
        if int(poses_per_leg) < model.n_params:
            raise DataError(
                f"{poses_per_leg} poses per leg cannot identify {model.n_params} parameters per leg; "
                f"use at least {model.n_params} (two to three times as many is the rule of thumb)"
            )
        self.model = model
        self.strategy = strategy
        self.poses_per_leg = int(poses_per_leg)
        self.criterion = criterion
        self.pooled = pooled
        self.weighted = weighted
        self.method = method
        self.margin = model.spec.default_margin if margin is None else float(margin)
        self.n_candidates = int(n_candidates)
        self.n_starts = int(n_starts)
        self.n_grid = int(n_grid)
        self.noise = noise or model.spec.noise
        self.seed = int(seed)
        self.executor = executor or SerialExecutor()

    def __getstate__(self):
        # the executor stays with the caller; workers get the settings and the model
        state = dict(self.__dict__)
        state["executor"] = None
        state.pop("_graph", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.executor = SerialExecutor()

    # -- pieces --------------------------------------------------------------------------------
    @property
    def workspace(self):
        """The usable workspace (nominal model, this margin)."""
        return self.model.workspace(self.margin)

    def candidates(self) -> np.ndarray:
        """The candidate pool, drawn in the usable workspace from the run's seed."""
        return self.workspace.sample(self.n_candidates, np.random.default_rng(_stream(self.seed, 0)))

    def _prediction(self, leg: int | None) -> np.ndarray | None:
        if self.criterion != "I":
            return None
        grid = self.workspace.grid(min(self.n_grid, 500))
        return prediction_matrix(self.model, self.model.nominal, grid, leg)

    def _leg_pool(self, pool: np.ndarray, k: int) -> np.ndarray:
        """The free columns of leg ``k``'s identification Jacobian over the pool, (P, 1, n_free)."""
        C = self.model.identification_jacobian(k, pool, self.model.nominal.array[k])
        return C[:, None, self.model.free]

    def _stacked_pool(self, pool: np.ndarray) -> np.ndarray:
        L, n = self.model.n_legs, int(self.model.free.sum())
        blocks = np.zeros((pool.shape[0], L, L * n))
        for k in range(L):
            blocks[:, k, k * n : (k + 1) * n] = self._leg_pool(pool, k)[:, 0, :]
        return blocks

    def _free_prediction(self, leg: int | None) -> np.ndarray | None:
        W = self._prediction(leg)
        if W is None or self.model.free.all():
            return W
        free = np.flatnonzero(np.tile(self.model.free, 1 if leg is not None else self.model.n_legs))
        return W[np.ix_(free, free)]

    def _design(self, blocks: np.ndarray, n_poses: int, seed, leg: int | None) -> DesignResult:
        try:
            return exchange_design(blocks, n_poses, criterion=self.criterion, n_starts=self.n_starts, seed=seed,
                                   prediction=self._free_prediction(leg))
        except IdentifiabilityError as exc:
            m = self.model
            legs = [leg] if leg is not None else range(m.n_legs)
            names = [f"{m.legs[k]}.{p}" for k in legs for p, f in zip(m.parameter_names, m.free) if f]
            report = identifiability(blocks.reshape(-1, blocks.shape[2]), names)
            where = f"leg {m.legs[leg]}" if leg is not None else "the stacked legs"
            raise IdentifiabilityError(
                f"{m.name}, {where}: {exc}. Over the whole candidate pool: {report}", report=report
            ) from exc

    def design_leg(self, pool: np.ndarray, k: int) -> tuple[np.ndarray, DesignResult]:
        """Divide and conquer: the ``poses_per_leg`` poses designed for leg ``k``."""
        res = self._design(self._leg_pool(pool, k), self.poses_per_leg, _stream(self.seed, 2, k), k)
        return pool[res.indices], res

    def design_common(self, pool: np.ndarray) -> tuple[np.ndarray, DesignResult]:
        """Traditional: ``poses_per_leg * n_legs`` common poses for the stacked matrix."""
        res = self._design(self._stacked_pool(pool), self.poses_per_leg * self.model.n_legs,
                           _stream(self.seed, 2, 10_000), None)
        return pool[res.indices], res

    def design(self) -> dict[str, np.ndarray]:
        """The designed poses: ``{leg name: poses}`` or ``{"common": poses}``."""
        pool = self.candidates()
        if self.strategy == "traditional":
            return {"common": self.design_common(pool)[0]}
        return {self.model.legs[k]: self.design_leg(pool, k)[0] for k in range(self.model.n_legs)}

    # -- the task graph ------------------------------------------------------------------------
    def graph(self) -> nx.DiGraph:
        """The protocol's task graph (nodes carry ``kind`` and ``leg``)."""
        g = nx.DiGraph()
        g.add_node("pool", kind="pool", leg=None)
        if self.strategy == "traditional":
            chain = ["design:all", "measure:all", "identify:all", "update:all"]
            for a in chain:
                g.add_node(a, kind=a.split(":")[0], leg=None)
            nx.add_path(g, ["pool", *chain, "evaluate"])
            g.nodes["evaluate"].update(kind="evaluate", leg=None)
            return g
        prev_update = None
        for k, leg in enumerate(self.model.legs):
            names = [f"{s}:{leg}" for s in ("design", "measure", "identify", "update")]
            for s, name in zip(("design", "measure", "identify", "update"), names):
                g.add_node(name, kind=s, leg=k)
            nx.add_path(g, ["pool", *names])
            if prev_update is not None:
                g.add_edge(prev_update, names[3])
            prev_update = names[3]
        if self.pooled:
            for leg in self.model.legs:
                for other in self.model.legs:
                    g.add_edge(f"measure:{other}", f"identify:{leg}")
        g.add_node("evaluate", kind="evaluate", leg=None)
        g.add_edge(prev_update, "evaluate")
        return g

    def _task(self, node: str, data: dict, results: dict, source: MeasurementSource, real, initial):
        kind, k = data["kind"], data["leg"]
        model = self.model
        if kind == "pool":
            return self.executor.submit(self.candidates)
        if kind == "design":
            pool = results["pool"]
            if k is None:
                return self.executor.submit(self.design_common, pool)
            return self.executor.submit(self.design_leg, pool, k)
        if kind == "measure":
            poses = results[node.replace("measure", "design")][0]
            legs = np.full(poses.shape[0], COMMON if k is None else k)
            return self.executor.submit(source.measure, poses, legs, _stream(self.seed, 1, 10_000 if k is None else k))
        if kind == "identify":
            if k is None:
                meas = results["measure:all"]
                return self.executor.submit(
                    identify, model, list(range(model.n_legs)), meas.poses, meas.joints, initial.array,
                    method=self.method, weighted=self.weighted, noise=self.noise)
            if self.pooled:
                meas = Measurements.concatenate([results[f"measure:{leg}"] for leg in model.legs])
            else:
                meas = results[f"measure:{model.legs[k]}"]
            return self.executor.submit(
                identify, model, [k], meas.poses, meas.joints[:, [k]], initial.array[[k]],
                method=self.method, weighted=self.weighted, noise=self.noise)
        if kind == "update":
            fut: Future = Future()
            if k is None:
                ident = results["identify:all"]
                fut.set_result(ParameterSet(model.legs, model.parameter_names, ident.x.reshape(model.n_legs, -1)))
            else:
                preds = [p for p in self._graph.predecessors(node) if p.startswith("update:")]
                base = results[preds[0]] if preds else initial
                fut.set_result(base.with_leg(k, results[f"identify:{model.legs[k]}"].x))
            return fut
        if kind == "evaluate":
            final = results["update:all"] if self.strategy == "traditional" else results[f"update:{model.legs[-1]}"]
            if real is None:
                fut = Future()
                fut.set_result(None)
                return fut
            return self.executor.submit(accuracy, model, self.workspace.grid(self.n_grid), final, real, initial)
        raise AssertionError(f"unknown task kind {kind}")  # pragma: no cover

    def run(self, source: MeasurementSource, *, real: ParameterSet | None = None,
            initial: ParameterSet | None = None) -> CalibrationResult:
        """Run the protocol against a measurement source.

        Parameters
        ----------
        source : MeasurementSource
            A :class:`~pmcal._simulation.VirtualMechanism`, or any object with ``measure``.
        real : ParameterSet, optional
            The truth, for evaluation; default ``source.real`` when the source has one.
        initial : ParameterSet, optional
            Starting model; default the nominal one (never mutated).
        """
        model = self.model
        initial = initial or model.nominal
        real = real if real is not None else getattr(source, "real", None)
        g = self.graph()
        self._graph = g
        results: dict[str, Any] = {}
        pending: dict[str, Future] = {}
        order = list(nx.lexicographical_topological_sort(g))
        done: set[str] = set()
        while len(done) < len(order):
            for node in order:
                if node in done or node in pending:
                    continue
                if all(p in done for p in g.predecessors(node)):
                    pending[node] = self._task(node, g.nodes[node], results, source, real, initial)
            # collect in the fixed order (deterministic whatever finishes first)
            for node in [n for n in order if n in pending]:
                results[node] = pending.pop(node).result()
                done.add(node)
        return self._result(g, results, real, initial)

    def _result(self, g, results, real, initial) -> CalibrationResult:
        model = self.model
        legs: list[LegOutcome] = []
        L, n = model.n_legs, model.n_params
        if self.strategy == "traditional":
            poses, _ = results["design:all"]
            meas = results["measure:all"]
            ident = results["identify:all"]
            final = results["update:all"]
            for k, leg in enumerate(model.legs):
                obs = observability_indices(ident.C[:, k, :][:, model.free])
                legs.append(LegOutcome(leg, poses, obs, ident, k))
            cost = {"regressor": [[L * n, L * n]], "inversion_cost": (L * n) ** 3,
                    "identification_rows": int(ident.regressor_shape[0])}
            numbers = meas.count(per_leg_reading=False)
            measured = meas
        else:
            parts = []
            for leg in model.legs:
                poses, _ = results[f"design:{leg}"]
                ident = results[f"identify:{leg}"]
                legs.append(LegOutcome(leg, poses, observability_indices(ident.C[:, 0, :][:, model.free]), ident, 0))
                parts.append(results[f"measure:{leg}"])
            final = results[f"update:{model.legs[-1]}"]
            measured = Measurements.concatenate(parts)
            cost = {"regressor": [[n, n]] * L, "inversion_cost": L * n**3,
                    "identification_rows": int(sum(lo.identification.regressor_shape[0] for lo in legs))}
            numbers = measured.count(per_leg_reading=not self.pooled)
        cost["measurements"] = numbers
        return CalibrationResult(
            mechanism=model.name, strategy=self.strategy, seed=self.seed, parameters=final,
            nominal=initial, real=real, legs=legs, measurements=measured, measured_numbers=numbers,
            accuracy=results["evaluate"], workspace=self.workspace.describe(), cost=cost, graph=g,
            options={"poses_per_leg": self.poses_per_leg, "criterion": self.criterion, "pooled": self.pooled,
                     "weighted": self.weighted, "method": self.method, "margin": self.margin},
        )
