"""The one calibration orchestrator: a strategy's task graph, run for simulation and for files.

Per design task: **design** the poses that make its legs' parameters observable, **measure**
there; per identification problem: **identify**, **update** the model; **evaluate** after all.
Which designs and problems there are is the strategy's business (:mod:`pmcal._strategies`);
solving a problem is the estimator's (:mod:`pmcal._estimators`); this module schedules them.

:meth:`CalibrationProtocol.run` runs the whole graph against a measurement source (a virtual
mechanism); :meth:`CalibrationProtocol.calibrate` runs its identify and update tasks on
measurements read from a file; the Monte Carlo (:mod:`pmcal._montecarlo`) designs with
:meth:`CalibrationProtocol.plan` and identifies many trials at once with
:meth:`CalibrationProtocol.identify_batch`. All three return or feed one result type,
:class:`CalibrationResult`.

The graph is a networkx DiGraph executed in a deterministic order
(``networkx.lexicographical_topological_sort``) through a concurrent.futures-style executor;
each task draws its random numbers from its own seed stream, so the result does not depend on
the executor or the order in which independent tasks finish.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._design import DesignResult, exchange_design, get_criterion, observability_indices
from ._estimators import Estimator, get_estimator
from ._evaluation import accuracy, prediction_matrix
from ._identify import IdentificationResult, identifiability, identify, identify_batch
from ._measurements import Measurements, MeasurementSource
from ._model import KinematicModel
from ._parameters import ParameterSet
from ._strategies import DesignTask, Strategy, Subproblem, get_strategy
from ._types import NoiseModel
from .exceptions import DataError, IdentifiabilityError, UnreachablePoseError

if TYPE_CHECKING:  # pragma: no cover
    import networkx as nx

__all__ = ["CalibrationProtocol", "CalibrationResult", "LegOutcome", "Plan", "SerialExecutor", "COMPARED"]

#: The strategies ``--strategy both`` compares (the table :data:`pmcal.STRATEGIES` holds every one).
COMPARED = ("divide-and-conquer", "traditional")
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


def _done(value: Any) -> Future:
    fut: Future = Future()
    fut.set_result(value)
    return fut


def _where(meas: Measurements, row: int) -> str:
    if meas.lines is not None:
        return f"{meas.source}, line {int(meas.lines[row])}"
    return f"{meas.source}, row {row}"


@dataclass(frozen=True)
class Plan:
    """The poses a strategy designed, with the design of each task.

    Attributes
    ----------
    poses : ndarray, shape (N, m)
        Every designed pose, task after task.
    tags : ndarray of int, shape (N,)
        ``Measurements.leg`` of each pose: its leg, or ``COMMON`` (-1) for a common pose.
    tasks : tuple of DesignTask
    designs : dict of str to (ndarray, DesignResult)
        Per task name, its poses and its design result.
    """

    poses: np.ndarray
    tags: np.ndarray
    tasks: tuple[DesignTask, ...]
    designs: dict[str, tuple[np.ndarray, DesignResult]]


@dataclass(frozen=True)
class LegOutcome:
    """One leg's part of a calibration.

    Attributes
    ----------
    leg : str
    poses : ndarray
        The poses the leg was identified from (for a simulated run, the poses designed for it or
        the common ones).
    observability : dict
        O1..O5 of the leg's identification matrix at those poses.
    identification : IdentificationResult
        Of the problem that identified the leg (shared by every leg of a stacked problem).
    index : int
        Position of the leg within ``identification``.
    rows : ndarray of int, optional
        The measurement rows the leg was identified from.
    """

    leg: str
    poses: np.ndarray
    observability: dict[str, float]
    identification: IdentificationResult
    index: int = 0
    rows: np.ndarray | None = None

    def _slice(self, values: np.ndarray) -> np.ndarray:
        n = values.size // len(self.identification.legs)
        return values[self.index * n : (self.index + 1) * n]

    @property
    def estimate(self) -> np.ndarray:
        """The leg's identified parameters."""
        return self.identification.leg_values(self.index)

    @property
    def std(self) -> np.ndarray:
        """Their standard errors."""
        return self._slice(self.identification.std)

    @property
    def crb_std(self) -> np.ndarray:
        """Square roots of the Cramér-Rao bound's diagonal for this leg."""
        return self._slice(np.sqrt(np.clip(np.diag(self.identification.crb), 0.0, None)))


@dataclass(frozen=True)
class CalibrationResult:
    """What a calibration produced: from a simulated run or from measurement files.

    Attributes
    ----------
    mechanism : str
    strategy : str
        The strategy's name.
    seed : int or None
        The run's seed (None for measurements from a file).
    parameters : ParameterSet
        The updated (identified) model; the starting set is left untouched.
    nominal : ParameterSet
        The starting parameters.
    real : ParameterSet or None
        The truth, when known (simulation).
    legs : list of LegOutcome
        One per leg, in the mechanism's order.
    measurements : Measurements
    measured_numbers : int
        How many numbers were measured (pose coordinates and the joint readings used).
    accuracy : dict or None
        Workspace accuracy before and after (m), when the truth is known.
    workspace : dict
        The usable workspace's description.
    cost : dict
        Table 3: regressor shapes, inversion cost ``sum(n^3)``, identification rows and the
        measured numbers.
    graph : networkx.DiGraph
        The task graph that was run.
    options : dict
        The settings (strategy, criterion, estimator, margin, noise...).
    source : str
        Where the measurements come from (``"simulation"`` or a file name).
    covariance : ndarray, shape (n_legs * n_params,)*2
        Of every parameter, legs in order (block diagonal across separately identified legs).
    outliers : list of dict
        Probable outliers (noise-whitened residual above 4), the largest first: ``leg``, ``row``,
        ``line`` (file line, or None), ``residual`` (joint units) and ``whitened``.
    """

    mechanism: str
    strategy: str
    seed: int | None
    parameters: ParameterSet
    nominal: ParameterSet
    real: ParameterSet | None
    legs: list[LegOutcome]
    measurements: Measurements = field(repr=False)
    measured_numbers: int
    accuracy: dict | None
    workspace: dict
    cost: dict
    graph: Any = field(repr=False)
    options: dict = field(default_factory=dict)
    source: str = "simulation"
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    outliers: list[dict[str, Any]] = field(default_factory=list)

    # -- the views of the file workflow's former report --------------------------------------
    @property
    def results(self) -> dict[str, IdentificationResult]:
        """Per leg name, the identification that identified it."""
        return {lo.leg: lo.identification for lo in self.legs}

    @property
    def indices(self) -> dict[str, int]:
        """Per leg name, its position inside its identification."""
        return {lo.leg: lo.index for lo in self.legs}

    @property
    def rows(self) -> dict[str, np.ndarray | None]:
        """Per leg name, the measurement rows it was identified from."""
        return {lo.leg: lo.rows for lo in self.legs}

    @property
    def std(self) -> np.ndarray:
        """Standard errors, shape ``(n_legs, n_params)``."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None)).reshape(self.parameters.array.shape)

    @property
    def success(self) -> bool:
        """Whether every identification converged."""
        return all(lo.identification.success for lo in self.legs)

    def __repr__(self) -> str:
        from ._display import calibration_repr

        return calibration_repr(self)

    def _repr_html_(self) -> str:
        from ._display import calibration_html

        return calibration_html(self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (SI units); outliers are given by file line."""
        legs = []
        for k, lo in enumerate(self.legs):
            ident = lo.identification
            params = []
            for j, name in enumerate(self.nominal.names):
                entry: dict[str, Any] = {"name": name, "nominal": float(self.nominal.array[k, j])}
                if self.real is not None:
                    entry["real"] = float(self.real.array[k, j])
                entry["estimated"] = float(lo.estimate[j])
                entry["std"] = float(lo.std[j])
                entry["crb"] = float(lo.crb_std[j])
                if name in ident.fixed:
                    entry["fixed"] = True
                params.append(entry)
            resid = ident.residuals[:, lo.index]
            legs.append({
                "leg": lo.leg,
                "poses": int(lo.poses.shape[0]),
                "converged": bool(ident.success),
                "iterations": int(ident.iterations),
                "status": ident.status,
                "observability": {key: float(v) for key, v in lo.observability.items()},
                "identifiability": ident.identifiability.as_dict(),
                "residual_rms": float(np.sqrt(np.mean(resid**2))),
                "chi2_dof": float(ident.chi2_dof),
                "parameters": params,
                "outliers": [o["line"] if o["line"] is not None else o["row"] for o in self.outliers if o["leg"] == lo.leg],
            })
        return {
            "strategy": self.strategy,
            "source": self.source,
            "legs": legs,
            "accuracy": self.accuracy,
            "measurements": self.measured_numbers,
            "poses_measured": int(len(self.measurements)),
            "cost": self.cost,
            "options": dict(self.options),
            "outliers": [dict(o) for o in self.outliers],
        }


class CalibrationProtocol:
    """Calibrate a mechanism with a strategy: divide and conquer (the paper), traditional, pooled...

    The one orchestrator of pmcal: simulated runs (:meth:`run`), measurements from files
    (:meth:`calibrate`) and Monte Carlo studies (:meth:`plan`, :meth:`identify_batch`) go
    through the same strategy, estimator and design criterion.

    Parameters
    ----------
    model : KinematicModel
    strategy : str or Strategy
        A name in :data:`pmcal.STRATEGIES` (``"divide-and-conquer"``, ``"traditional"``,
        ``"pooled-divide-and-conquer"``) or a :class:`pmcal.Strategy`.
    poses_per_leg : int
        Poses designed per leg; the traditional strategy designs ``poses_per_leg * n_legs``
        common poses, so both measure the same number of poses.
    criterion : str
        Pose-design criterion: the paper's observability index ``"O1"`` (D-optimal), ``"I"``
        (the predicted positioning error averaged over the workspace), or another name in the
        criteria table.
    pooled : bool
        Divide and conquer only: every leg uses every measured pose (the
        ``"pooled-divide-and-conquer"`` strategy).
    weighted : bool
        Errors-in-variables weighted (generalised) least squares instead of ordinary.
    method : str or Estimator
        The estimator: a name in :data:`pmcal.ESTIMATORS` or a configured :class:`pmcal.Estimator`
        (which then decides ``weighted`` itself).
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

    def __init__(self, model: KinematicModel, *, strategy: str | Strategy = "divide-and-conquer",
                 poses_per_leg: int = 18, criterion: str = "O1", pooled: bool = False, weighted: bool = False,
                 method: str | Estimator = "gauss-newton", margin: float | None = None, n_candidates: int = 2000,
                 n_starts: int = 4, n_grid: int = 2000, noise: NoiseModel | None = None, seed: int = 0,
                 executor=None):
        self.strategy = get_strategy(strategy, pooled=pooled)
        get_criterion(criterion)
        n_free = int(model.free.sum())
        if int(poses_per_leg) < n_free:
            raise DataError(
                f"{poses_per_leg} poses per leg cannot identify {n_free} parameters per leg; "
                f"use at least {n_free} (two to three times as many is the rule of thumb)"
            )
        self.model = model
        self.estimator = get_estimator(method, weighted=weighted)
        self.poses_per_leg = int(poses_per_leg)
        self.criterion = criterion
        self.margin = model.spec.default_margin if margin is None else float(margin)
        self.n_candidates = int(n_candidates)
        self.n_starts = int(n_starts)
        self.n_grid = int(n_grid)
        self.noise = noise or model.spec.noise
        self.seed = int(seed)
        self.executor = executor or SerialExecutor()

    @property
    def pooled(self) -> bool:
        """Whether every leg uses every measured pose (the strategy reads every encoder)."""
        return self.strategy.reads_every_encoder and self.strategy.per_leg_designs

    @property
    def weighted(self) -> bool:
        """Whether the estimator weights the residuals by their noise covariance."""
        return self.estimator.weighted

    @property
    def method(self) -> str:
        """The estimator's name."""
        return self.estimator.name

    def __getstate__(self):
        # the executor stays with the caller; workers get the settings and the model
        state = dict(self.__dict__)
        state["executor"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.executor = SerialExecutor()

    def options(self) -> dict[str, Any]:
        """The settings, JSON-ready."""
        noise = self.noise
        pose = np.asarray(noise.pose, float)
        return {"strategy": self.strategy.name, "poses_per_leg": self.poses_per_leg, "criterion": self.criterion,
                "pooled": self.pooled, "weighted": self.weighted, "method": self.method, "margin": self.margin,
                "noise": {"pose": float(pose) if pose.ndim == 0 else pose.tolist(), "joint": float(noise.joint)}}

    # -- design ----------------------------------------------------------------------------------
    @property
    def workspace(self):
        """The usable workspace (nominal model, this margin)."""
        return self.model.workspace(self.margin)

    def candidates(self) -> np.ndarray:
        """The candidate pool, drawn in the usable workspace from the run's seed."""
        return self.workspace.sample(self.n_candidates, np.random.default_rng(_stream(self.seed, 0)))

    def _blocks(self, pool: np.ndarray, legs: tuple[int, ...]) -> np.ndarray:
        """The free columns of the legs' stacked identification Jacobian over the pool, (P, L, L n_free)."""
        m = self.model
        free = m.free
        nf = int(free.sum())
        blocks = np.zeros((pool.shape[0], len(legs), len(legs) * nf))
        for i, k in enumerate(legs):
            blocks[:, i, i * nf : (i + 1) * nf] = m.identification_jacobian(k, pool, m.nominal.array[k])[:, free]
        return blocks

    def _prediction(self, legs: tuple[int, ...]) -> np.ndarray | None:
        """The I criterion's workspace-averaged error sensitivity over the legs' free parameters."""
        if not get_criterion(self.criterion).needs_prediction:
            return None
        m = self.model
        grid = self.workspace.grid(min(self.n_grid, 500))
        W = prediction_matrix(m, m.nominal, grid, legs[0] if len(legs) == 1 else None)
        free = np.flatnonzero(np.tile(m.free, len(legs)))
        return W[np.ix_(free, free)]

    def design_task(self, pool: np.ndarray, task: DesignTask) -> tuple[np.ndarray, DesignResult]:
        """The poses of one design task, chosen from the pool, and the design's result."""
        blocks = self._blocks(pool, task.legs)
        try:
            res = exchange_design(blocks, task.n_poses, criterion=self.criterion, n_starts=self.n_starts,
                                  seed=_stream(self.seed, 2, task.key), prediction=self._prediction(task.legs))
        except IdentifiabilityError as exc:
            m = self.model
            names = [f"{m.legs[k]}.{p}" for k in task.legs for p, f in zip(m.parameter_names, m.free) if f]
            report = identifiability(blocks.reshape(-1, blocks.shape[2]), names)
            where = f"leg {m.legs[task.legs[0]]}" if len(task.legs) == 1 else "the stacked legs"
            raise IdentifiabilityError(
                f"{m.name}, {where}: {exc}. Over the whole candidate pool: {report}", report=report
            ) from exc
        return pool[res.indices], res

    def design_leg(self, pool: np.ndarray, k: int) -> tuple[np.ndarray, DesignResult]:
        """The ``poses_per_leg`` poses designed for leg ``k`` alone."""
        return self.design_task(pool, DesignTask(self.model.legs[k], (k,), self.poses_per_leg, k, k))

    def design_common(self, pool: np.ndarray) -> tuple[np.ndarray, DesignResult]:
        """``poses_per_leg * n_legs`` common poses for the stacked matrix of every leg."""
        task = get_strategy("traditional").design_tasks(self.model, self.poses_per_leg)[0]
        return self.design_task(pool, task)

    def plan(self) -> Plan:
        """Every design task of the strategy, run on one candidate pool."""
        pool = self.candidates()
        tasks = tuple(self.strategy.design_tasks(self.model, self.poses_per_leg))
        designs = {t.name: self.design_task(pool, t) for t in tasks}
        poses = np.vstack([designs[t.name][0] for t in tasks])
        tags = np.concatenate([np.full(t.n_poses, t.tag) for t in tasks])
        return Plan(poses, tags, tasks, designs)

    def design(self) -> dict[str, np.ndarray]:
        """The designed poses: ``{leg name: poses}``, or ``{"common": poses}`` for common designs."""
        plan = self.plan()
        return {("common" if t.tag < 0 else t.name): plan.designs[t.name][0] for t in plan.tasks}

    # -- the task graph --------------------------------------------------------------------------
    def graph(self) -> nx.DiGraph:
        """The protocol's task graph (nodes carry ``kind`` and ``task``)."""
        return self.strategy.graph(self.model, self.poses_per_leg)

    def _identify(self, measurements: Measurements, sub: Subproblem, initial: ParameterSet) -> IdentificationResult:
        """Solve one identification problem; file measurements get their file lines in errors."""
        rows, legs = sub.rows, list(sub.legs)
        try:
            return identify(self.model, legs, measurements.poses[rows], measurements.joints[np.ix_(rows, np.array(legs))],
                            initial.array[legs], method=self.estimator, noise=self.noise)
        except IdentifiabilityError as exc:
            if measurements.lines is None:
                raise
            raise IdentifiabilityError(f"{measurements.source}: {exc}", report=exc.report) from exc
        except UnreachablePoseError as exc:
            if measurements.lines is None:
                raise
            where = ""
            if exc.indices is not None and len(exc.indices):
                where = f", {_where(measurements, int(rows[int(exc.indices[0])]))}"
            raise UnreachablePoseError(f"{measurements.source}{where}: during identification: {exc}", leg=exc.leg,
                                       indices=exc.indices) from exc

    def _execute(self, g: nx.DiGraph, handlers: dict[str, Callable[[str, Any, dict], Future]]) -> dict[str, Any]:
        """Run the graph's nodes in a deterministic order; each handler returns a future."""
        import networkx as nx

        results: dict[str, Any] = {}
        pending: dict[str, Future] = {}
        order = list(nx.lexicographical_topological_sort(g))
        done: set[str] = set()
        while len(done) < len(order):
            for node in order:
                if node in done or node in pending:
                    continue
                if all(p in done for p in g.predecessors(node)):
                    data = g.nodes[node]
                    pending[node] = handlers[data["kind"]](node, data["task"], results)
            # collect in the fixed order (deterministic whatever finishes first)
            for node in [n for n in order if n in pending]:
                results[node] = pending.pop(node).result()
                done.add(node)
        return results

    def _handlers(self, g, source, real, initial, measurements: Measurements | None):
        """The task kinds of the graph, each a function ``(node, task, results) -> Future``."""
        model, ex = self.model, self.executor
        tasks = {t.name: t for t in self.strategy.design_tasks(model, self.poses_per_leg)}

        def inputs(name: str, results: dict) -> Measurements:
            if measurements is not None:
                return measurements
            return Measurements.concatenate([results[f"measure:{s}"] for s in self.strategy.inputs(model, name)])

        def pool(node, task, results):
            return ex.submit(self.candidates)

        def design(node, task, results):
            return ex.submit(self.design_task, results["pool"], tasks[task])

        def measure(node, task, results):
            poses = results[f"design:{task}"][0]
            t = tasks[task]
            return ex.submit(source.measure, poses, np.full(poses.shape[0], t.tag), _stream(self.seed, 1, t.key))

        def identify_(node, task, results):
            meas = inputs(task, results)
            sub = next(s for s in self.strategy.subproblems(model, meas) if s.name == task)
            return ex.submit(self._identify, meas, sub, initial)

        def update(node, task, results):
            previous = [p for p in g.predecessors(node) if g.nodes[p]["kind"] == "update"]
            base = results[previous[0]] if previous else initial
            ident = results[f"identify:{task}"]
            values = base.array.copy()
            legs = [model.leg_index(leg) for leg in ident.legs]
            values[legs] = ident.x.reshape(len(legs), -1)
            return _done(ParameterSet(base.legs, base.names, values))

        def evaluate(node, task, results):
            final = results[next(iter(g.predecessors(node)))]
            if real is None:
                return _done(None)
            return ex.submit(accuracy, model, self.workspace.grid(self.n_grid), final, real, initial)

        return {"pool": pool, "design": design, "measure": measure, "identify": identify_, "update": update,
                "evaluate": evaluate}

    def run(self, source: MeasurementSource, *, real: ParameterSet | None = None,
            initial: ParameterSet | None = None) -> CalibrationResult:
        """Run the whole protocol against a measurement source.

        Parameters
        ----------
        source : MeasurementSource
            A :class:`~pmcal.VirtualMechanism`, or any object with ``measure``.
        real : ParameterSet, optional
            The truth, for evaluation; default ``source.real`` when the source has one.
        initial : ParameterSet, optional
            Starting model; default the nominal one (never mutated).

        Returns
        -------
        CalibrationResult
        """
        initial = initial or self.model.nominal
        real = real if real is not None else getattr(source, "real", None)
        g = self.graph()
        results = self._execute(g, self._handlers(g, source, real, initial, None))
        tasks = self.strategy.design_tasks(self.model, self.poses_per_leg)
        measured = Measurements.concatenate([results[f"measure:{t.name}"] for t in tasks])
        designed = {t.name: results[f"design:{t.name}"][0] for t in tasks}
        return self._result(g, results, measured, real, initial, designed, seed=self.seed)

    def calibrate(self, measurements: Measurements, *, initial: ParameterSet | None = None,
                  real: ParameterSet | None = None) -> CalibrationResult:
        """Identify from given measurements (e.g. read from a file): the graph's identify and update tasks.

        Parameters
        ----------
        measurements : Measurements
            Rows tagged with their leg (or common); every leg needs at least as many rows as
            free parameters, which :meth:`Strategy.check_rows` verifies first.
        initial : ParameterSet, optional
            Starting parameters (e.g. a previous calibration); default the nominal ones.
        real : ParameterSet, optional
            The truth, when known, for the workspace accuracy.

        Returns
        -------
        CalibrationResult
        """
        initial = initial or self.model.nominal
        self.strategy.check_rows(self.model, measurements)
        full = self.graph()
        g = full.subgraph([n for n, d in full.nodes(data=True) if d["kind"] in ("identify", "update", "evaluate")])
        results = self._execute(g, self._handlers(g, None, real, initial, measurements))
        return self._result(g, results, measurements, real, initial, None, seed=None)

    def _result(self, g, results, measured: Measurements, real, initial, designed, *, seed) -> CalibrationResult:
        model = self.model
        subs = self.strategy.subproblems(model, measured) if designed is None else None
        legs: list[LegOutcome] = []
        L, n = model.n_legs, model.n_params
        cov = np.zeros((L * n, L * n))
        outliers: list[dict[str, Any]] = []
        shapes, rows_total = [], 0
        for name in self.strategy.subproblem_names(model):
            ident: IdentificationResult = results[f"identify:{name}"]
            idx = [model.leg_index(leg) for leg in ident.legs]
            block = np.concatenate([np.arange(k * n, (k + 1) * n) for k in idx])
            cov[np.ix_(block, block)] = ident.cov
            shapes.append([len(idx) * n, len(idx) * n])
            rows_total += int(ident.regressor_shape[0])
            rows = next(s.rows for s in subs if s.name == name) if subs is not None else None
            outliers.extend(self._outliers(measured, ident, rows))
            for i, k in enumerate(idx):
                poses = designed[name] if designed is not None else measured.poses[rows]
                obs = observability_indices(ident.C[:, i, :][:, model.free])
                legs.append(LegOutcome(model.legs[k], poses, obs, ident, i, rows))
        legs.sort(key=lambda lo: model.leg_index(lo.leg))
        outliers.sort(key=lambda o: -abs(o["whitened"]))
        numbers = self.strategy.measured_numbers(measured)
        cost = {"regressor": shapes, "inversion_cost": int(sum(a**3 for a, _ in shapes)),
                "identification_rows": rows_total, "measurements": numbers}
        final = results[next(iter(g.predecessors("evaluate")))]
        return CalibrationResult(
            mechanism=model.name, strategy=self.strategy.name, seed=seed, parameters=final, nominal=initial,
            real=real, legs=legs, measurements=measured, measured_numbers=numbers, accuracy=results["evaluate"],
            workspace=self.workspace.describe(), cost=cost, graph=g, options=self.options(),
            source=measured.source, covariance=cov, outliers=outliers,
        )

    def _outliers(self, measured: Measurements, ident: IdentificationResult, rows) -> list[dict[str, Any]]:
        """The rows whose noise-whitened residual exceeds 4, with their worst leg."""
        out = []
        white = ident.whitened
        for r in ident.outliers:
            i = int(np.argmax(np.abs(white[r])))
            row = int(rows[r]) if rows is not None else int(r)
            out.append({"leg": ident.legs[i], "row": row,
                        "line": None if measured.lines is None or rows is None else int(measured.lines[row]),
                        "residual": float(ident.residuals[r, i]), "whitened": float(white[r, i])})
        return out

    # -- many trials at once ---------------------------------------------------------------------
    def identify_batch(self, measurements: list[Measurements], initial: ParameterSet | None = None) -> dict[str, dict]:
        """Identify many measurement sets of the same layout at once (Monte Carlo trials).

        Every set must have the rows of the same plan (same tags, same order). Each
        identification problem of the strategy is solved for all sets together by the
        estimator's batched path (:func:`pmcal.identify_batch`).

        Returns
        -------
        dict
            Per problem name: the arrays of :func:`pmcal.identify_batch` and ``legs``.
        """
        initial = initial or self.model.nominal
        out = {}
        P = np.stack([m.poses for m in measurements])
        Q = np.stack([m.joints for m in measurements])
        for sub in self.strategy.subproblems(self.model, measurements[0]):
            legs = list(sub.legs)
            res = identify_batch(self.model, legs, P[:, sub.rows], Q[:, sub.rows][:, :, legs], initial.array[legs],
                                 method=self.estimator, noise=self.noise)
            out[sub.name] = {**res, "legs": sub.legs}
        return out
