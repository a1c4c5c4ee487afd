"""pmcal's benchmark suite: each entry times pmcal against a baseline measured in the same run.

Every entry is a dict ``{name, baseline, ratio, detail}``; ``ratio`` is how many times faster
pmcal is than the baseline (``baseline time / pmcal time``, both taken with
``time.perf_counter``, best of a few repeats), so ``ratio < 1`` means pmcal is slower. The
``detail`` string gives the raw times, the problem sizes and the accuracy checks (agreeing
designs, parameter errors, kernel differences).

Benchmarks
----------
* pose design: :func:`pmcal._bench_design.bench_design` (whole Woodbury exchange against the
  same exchange rescoring every candidate by SVD, batched in numpy and in a Python loop), and
  one add-step of the exchange against a Python loop computing an SVD per candidate;
* identification: pmcal's per-leg Gauss-Newton (analytic Jacobians, divide and conquer) on the
  planar 5R against ``scipy.optimize.least_squares`` with a finite-difference Jacobian on the
  stacked 12-parameter problem written by hand in numpy;
* divide and conquer against one stacked dense solve, as the number of legs grows (a synthetic
  2-D cable array with L identical legs);
* Monte Carlo trials per second against re-running the protocol (redesigning) per trial;
* framework overhead: ``identification_jacobian`` against a hand-written numpy kernel, and the
  time to build the 5R model from its sympy specification.

Run ``pmcal bench`` (``--quick`` for a smoke run, ``--json`` for a JSON document).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy

from . import Coordinate, IKBranch, LegData, LegTemplate, MechanismSpec, NoiseModel, Parameter
from ._bench_coupled import bench_coupled_legs
from ._bench_design import _structured_pool, bench_design
from ._bench_startup import bench_startup
from ._design import _column_scale, _FastScorer, _ridge_for
from ._identify import identify
from ._model import KinematicModel
from ._montecarlo import monte_carlo
from ._pipeline import COMPARED, CalibrationProtocol
from ._registry import build_model
from ._simulation import VirtualMechanism
from ._workspace import Workspace

__all__ = ["run_benchmarks", "hand_jacobian_5r", "hand_ik_5r", "cable_array_spec", "BoxWorkspace"]


def _best(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Best wall time of ``repeats`` calls of ``fn`` (perf_counter) and the last result."""
    best, out = np.inf, None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _entry(name: str, baseline: str, ratio: float, detail: str) -> dict:
    return {"name": name, "baseline": baseline, "ratio": float(ratio), "detail": detail}


# --------------------------------------------------------------------------------------------
# a. pose design: one add-step against an SVD per candidate in a Python loop
# --------------------------------------------------------------------------------------------


def bench_design_step(pool_size: int = 3000, n_params: int = 6, n_poses: int = 18, seed: int = 0,
                      quick: bool = False) -> dict:
    """One add-step of the exchange over the pool: Woodbury scores vs a loop of SVDs.

    Both start from the exchange's first random start (same ``seed``, same draw as
    :func:`~pmcal._design.exchange_design`) on the same column-equilibrated pool and must pick
    the same candidate to add.
    """
    pool = _structured_pool(pool_size, n_params, seed)[:, None, :]  # (P, 1, n)
    scaled = pool / _column_scale(pool)
    p, _, n = scaled.shape
    rng = np.random.default_rng(seed)
    start = rng.choice(np.arange(p), size=n_poses, replace=False)
    mean_trace = float(np.sum(scaled**2) / p) * n_poses
    ridge = _ridge_for(scaled, start, mean_trace)
    in_design = np.zeros(p, bool)
    in_design[start] = True
    cand = np.flatnonzero(~in_design)

    scorer = _FastScorer(scaled, "D", None)
    scorer.reset(start, ridge)

    def fast():
        vals = scorer.add_values(cand, start)  # absolute log det M after each addition
        return int(cand[np.argmax(vals)]), vals

    base_rows = scaled[start, 0, :]
    if ridge > 0.0:
        base_rows = np.vstack([base_rows, np.sqrt(ridge) * np.eye(n)])

    def loop():
        vals = np.empty(cand.size)
        for i, c in enumerate(cand):
            a = np.vstack([base_rows, scaled[c]])
            s = np.linalg.svd(a, compute_uv=False)
            vals[i] = 2.0 * np.log(s).sum()
        return int(cand[np.argmax(vals)]), vals

    t_fast, (i_fast, v_fast) = _best(fast, 7 if not quick else 3)
    t_loop, (i_loop, v_loop) = _best(loop, 3 if not quick else 1)
    dv = float(np.max(np.abs(v_fast - v_loop)))
    detail = (
        f"per add-step over a pool of {p} x {n} (start of {n_poses} poses, {cand.size} candidates): "
        f"Woodbury scores {t_fast * 1e3:.3f} ms, Python loop of np.linalg.svd {t_loop * 1e3:.1f} ms; "
        f"ratio is per step (whole exchanges: previous entry); same candidate added: {i_fast == i_loop} "
        f"(index {i_fast}); max |log det difference| {dv:.2e}"
    )
    return _entry("pose design: one exchange add-step", "SVD per candidate in a Python loop",
                  t_loop / t_fast, detail)


# --------------------------------------------------------------------------------------------
# b. identification: pmcal per-leg Gauss-Newton vs scipy least_squares (2-point), stacked
# --------------------------------------------------------------------------------------------


def hand_ik_5r(poses: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Elbows-out IK of one 5R leg written by hand in numpy: ``q(r, phi)``, shape (N,)."""
    l, L, ax, ay, k, g = phi
    dx, dy = poses[:, 0] - ax, poses[:, 1] - ay
    d2 = dx * dx + dy * dy
    alpha = np.arccos((d2 + l * l - L * L) / (2.0 * l * np.sqrt(d2)))
    theta = np.arctan2(dy, dx) - np.sign(ax) * alpha
    return (theta - g) / k


def bench_identification(quick: bool = False, seed: int = 0) -> dict:
    """Divide-and-conquer Gauss-Newton (pmcal) vs scipy least_squares on the stacked 5R problem."""
    from scipy.optimize import least_squares

    model = build_model("planar-5r")
    proto = CalibrationProtocol(model, n_candidates=500 if quick else 2000, n_starts=1 if quick else 4, seed=seed)
    designs = proto.design()
    sim = VirtualMechanism(model)
    truth = sim.real.array
    meas = [sim.measure(designs[leg], np.full(len(designs[leg]), k), seed + 100 + k)
            for k, leg in enumerate(model.legs)]
    L, n = model.n_legs, model.n_params
    x0 = model.nominal.array

    def pmcal_dc():
        return np.vstack([identify(model, [k], m.poses, m.joints[:, [k]], x0[[k]]).x for k, m in enumerate(meas)])

    data = [(m.poses, m.joints[:, k]) for k, m in enumerate(meas)]

    def residuals(x):
        ph = x.reshape(L, n)
        return np.concatenate([q - hand_ik_5r(r, ph[k]) for k, (r, q) in enumerate(data)])

    def scipy_stacked():
        return least_squares(residuals, x0.reshape(-1), jac="2-point", xtol=1e-12, ftol=1e-12, gtol=1e-12)

    reps = 2 if quick else 5
    t_dc, est_dc = _best(pmcal_dc, reps)
    t_sp, sol = _best(scipy_stacked, reps)
    est_sp = sol.x.reshape(L, n)
    err_dc = float(np.abs(est_dc - truth).max())
    err_sp = float(np.abs(est_sp - truth).max())
    detail = (
        f"5R, {L} legs x {len(data[0][0])} designed poses, same simulated measurements: pmcal per-leg "
        f"Gauss-Newton (analytic Jacobians, with covariance/CRB/identifiability reports) {t_dc * 1e3:.2f} ms, "
        f"scipy least_squares ('2-point' Jacobian, trf, tol 1e-12, {L * n} parameters stacked, "
        f"{sol.nfev} evaluations) {t_sp * 1e3:.2f} ms; max |parameter error| vs truth: pmcal {err_dc:.3e}, "
        f"scipy {err_sp:.3e}; max |pmcal - scipy| {float(np.abs(est_dc - est_sp).max()):.2e}"
    )
    return _entry("identification: divide and conquer, analytic Gauss-Newton",
                  "scipy least_squares, 2-point FD Jacobian, stacked", t_sp / t_dc, detail)


# --------------------------------------------------------------------------------------------
# c. divide and conquer vs one stacked dense solve as the number of legs grows
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BoxWorkspace(Workspace):
    """An axis-aligned box of pose coordinates (SI units)."""

    low: tuple[float, ...]
    high: tuple[float, ...]
    margin: float = 0.0

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` poses drawn uniformly in the box."""
        return rng.uniform(self.low, self.high, size=(n, len(self.low)))

    def contains(self, poses) -> np.ndarray:
        """Whether each pose lies in the box."""
        p = np.atleast_2d(np.asarray(poses, float))
        return np.all((p >= self.low) & (p <= self.high), axis=1)

    def grid(self, n: int) -> np.ndarray:
        """A regular grid of about ``n`` poses over the box."""
        m = len(self.low)
        k = max(2, int(round(n ** (1.0 / m))))
        axes = [np.linspace(a, b, k) for a, b in zip(self.low, self.high)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, m)

    def describe(self) -> dict[str, Any]:
        """The box as a JSON-ready dictionary."""
        return {"type": "box", "low": list(self.low), "high": list(self.high), "margin": self.margin}


def _fixed_workspace(box: Workspace, context: Any) -> Workspace:
    """A workspace callback that returns the same box whatever the margin."""
    return box


def cable_array_spec(n_legs: int, radius: float = 2.0) -> MechanismSpec:
    """A point ``p = (x, y)`` held by ``n_legs`` cables from anchors on a circle.

    Leg ``k``: ``||p - a_k||^2 - (rho0_k + q_k)^2 = 0`` with parameters ``ax, ay, rho0``. It has
    more legs than pose coordinates (over-constrained): only per-leg pieces (IK, Jacobians) are
    meaningful, not forward kinematics.
    """
    x, y, q = sympy.symbols("x y q", real=True)
    ax, ay, rho0 = sympy.symbols("ax ay rho0", real=True)
    leg = LegTemplate(
        joint=Coordinate(q, "m", "cable length paid out beyond rho0"),
        parameters=(Parameter(ax, "m", "anchor x"), Parameter(ay, "m", "anchor y"),
                    Parameter(rho0, "m", "cable length at zero reading")),
        constraint=(x - ax) ** 2 + (y - ay) ** 2 - (rho0 + q) ** 2,
        ik_branches=(IKBranch("taut", solution=sympy.sqrt((x - ax) ** 2 + (y - ay) ** 2) - rho0),),
    )
    ang = 2.0 * np.pi * np.arange(n_legs) / n_legs
    legs = tuple(LegData(str(k + 1), {"ax": float(radius * np.cos(a)), "ay": float(radius * np.sin(a)), "rho0": 0.5})
                 for k, a in enumerate(ang))
    box = BoxWorkspace((-0.5, -0.5), (0.5, 0.5))
    return MechanismSpec(
        name=f"bench-cable-array-{n_legs}", description=f"synthetic planar cable array, {n_legs} legs",
        pose=(Coordinate(x, "m", "point x"), Coordinate(y, "m", "point y")), leg=leg, legs=legs,
        working_mode="taut", assembly_mode="n/a (over-constrained point)", workspace=functools.partial(_fixed_workspace, box),
        home=(0.0, 0.0), noise=NoiseModel(1e-4, 1e-4),
    )


def bench_legs(n_legs: int, n_poses: int = 12, seed: int = 0) -> dict:
    """L per-leg n x n solves against one dense (nL x nL) block-diagonal normal-equations solve."""
    t0 = time.perf_counter()
    spec = cable_array_spec(n_legs)
    model = KinematicModel(spec)  # not build_model: no cache entry per synthetic L
    rng = np.random.default_rng(seed)
    poses = model.workspace(0.0).sample(n_poses, rng)
    phis = model.nominal.array
    C = [model.identification_jacobian(k, poses, phis[k]) for k in range(n_legs)]
    t_jac = time.perf_counter() - t0
    n = model.n_params
    e = rng.normal(size=(n_legs, n_poses)) * 1e-4
    A = np.stack([c.T @ c for c in C])  # (L, n, n) normal blocks, shared by both solvers
    b = np.stack([c.T @ e[k] for k, c in enumerate(C)])

    def per_leg():
        return np.concatenate([np.linalg.solve(A[k], b[k]) for k in range(n_legs)])

    def dense():
        N = n * n_legs
        M = np.zeros((N, N))
        for k in range(n_legs):
            M[k * n:(k + 1) * n, k * n:(k + 1) * n] = A[k]
        return np.linalg.solve(M, b.reshape(-1))

    reps = 3 if n_legs <= 200 else 2
    t_leg, x_leg = _best(per_leg, reps)
    t_dense, x_dense = _best(dense, reps)
    diff = float(np.abs(x_leg - x_dense).max() / max(np.abs(x_dense).max(), 1e-300))
    detail = (
        f"cable array, L = {n_legs} legs x {n} parameters, {n_poses} poses: {n_legs} per-leg {n}x{n} solves "
        f"{t_leg * 1e3:.3f} ms vs dense {n * n_legs}x{n * n_legs} block-diagonal assembly + np.linalg.solve "
        f"{t_dense * 1e3:.3f} ms (same normal blocks C_k^T C_k from identification_jacobian; model + "
        f"Jacobians {t_jac * 1e3:.1f} ms); relative solution difference {diff:.1e}"
    )
    return _entry(f"divide and conquer, L = {n_legs} legs", f"stacked dense {n * n_legs}x{n * n_legs} solve",
                  t_dense / t_leg, detail)


# --------------------------------------------------------------------------------------------
# d. Monte Carlo trials per second
# --------------------------------------------------------------------------------------------


def bench_monte_carlo(quick: bool = False, seed: int = 0) -> dict:
    """monte_carlo (design once, both strategies per trial) vs one protocol run per strategy."""
    model = build_model("planar-5r")
    model.workspace()  # the usable workspace is cached on the model for both sides
    trials = 20 if quick else 200
    t_mc, _ = _best(lambda: monte_carlo(model, trials=trials, evaluate=True, n_grid=400, seed=seed), 1)

    def one_trial():
        for s in COMPARED:
            CalibrationProtocol(model, strategy=s, n_grid=400, seed=seed + 1).run(VirtualMechanism(model))

    t_trial, _ = _best(one_trial, 2 if quick else 3)
    per = t_mc / trials
    detail = (
        f"5R, both strategies, 18 poses per leg, evaluation on 400 grid points: monte_carlo {trials} trials "
        f"in {t_mc:.2f} s = {trials / t_mc:.1f} trials/s (designs once, included); baseline one trial = "
        f"CalibrationProtocol(...).run(VirtualMechanism(...)) per strategy, redesigning, "
        f"{t_trial * 1e3:.1f} ms = {1.0 / t_trial:.2f} trials/s; ratio per trial"
    )
    return _entry("Monte Carlo trials per second", "CalibrationProtocol.run per trial (redesign)",
                  t_trial / per, detail)


# --------------------------------------------------------------------------------------------
# e. framework overhead
# --------------------------------------------------------------------------------------------


def hand_jacobian_5r(poses: np.ndarray, q: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``C = -f_phi / f_q`` of Eq. 11 for one 5R leg, written out by hand; shape (N, 6).

    ``f = u^2 + v^2 - L^2`` with ``u = x - l cos(t) - Ax``, ``v = y - l sin(t) - Ay`` and
    ``t = k q + gamma``; parameters ordered ``l, L, Ax, Ay, k, gamma``.
    """
    l, L, ax, ay, k, g = phi
    t = k * q + g
    c, s = np.cos(t), np.sin(t)
    u = poses[:, 0] - l * c - ax
    v = poses[:, 1] - l * s - ay
    f_t = 2.0 * l * (u * s - v * c)
    inv = -1.0 / (f_t * k)  # -1 / f_q
    out = np.empty((poses.shape[0], 6))
    out[:, 0] = -2.0 * (u * c + v * s) * inv
    out[:, 1] = -2.0 * L * inv
    out[:, 2] = -2.0 * u * inv
    out[:, 3] = -2.0 * v * inv
    out[:, 4] = f_t * q * inv
    out[:, 5] = f_t * inv
    return out


def bench_overhead(quick: bool = False, seed: int = 0) -> dict:
    """identification_jacobian on 100,000 poses vs the hand-written kernel; model build time."""
    model = build_model("planar-5r")
    n_poses = 100_000
    poses = model.workspace().sample(n_poses, np.random.default_rng(seed))
    phi = model.nominal.array[0]
    q = model.inverse_leg(0, poses, phi)
    reps = 3 if quick else 7
    t_pm, C_pm = _best(lambda: model.identification_jacobian(0, poses, phi, q=q), reps)
    t_hand, C_hand = _best(lambda: hand_jacobian_5r(poses, q, phi), reps)
    diff = float(np.abs(C_pm - C_hand).max())
    scale = float(np.abs(C_pm).max())
    equal = bool(diff <= 1e-12 * max(1.0, scale))
    t_build, _ = _best(lambda: KinematicModel(model.spec), 1 if quick else 3)
    detail = (
        f"{n_poses} 5R poses, leg 1, joint readings given: identification_jacobian {t_pm * 1e3:.2f} ms "
        f"(lambdified sympy derivatives) vs hand-written numpy C = -f_phi/f_q of Eq. 11 {t_hand * 1e3:.2f} ms; "
        f"equal to 1e-12: {equal} (max |diff| {diff:.1e}, max |C| {scale:.3g}); ratio < 1 means pmcal "
        f"is slower; building the 5R model from its sympy spec (KinematicModel, fresh) {t_build * 1e3:.1f} ms"
    )
    return _entry("framework overhead: identification_jacobian", "hand-written numpy kernel",
                  t_hand / t_pm, detail)


# --------------------------------------------------------------------------------------------


def run_benchmarks(quick: bool = False, progress: bool = False) -> list[dict]:
    """Run every benchmark; each result is ``{name, baseline, ratio, detail}``.

    Parameters
    ----------
    quick : bool
        Smaller problems and fewer repeats (a smoke run of a few seconds).
    progress : bool
        Print each benchmark's name on standard error as it starts.
    """
    legs = (6, 50) if quick else (6, 50, 200, 1000)
    jobs: list[tuple[str, Callable[[], dict | list[dict]]]] = [
        ("pose design", lambda: bench_design(quick=quick)),
        ("pose design step", lambda: bench_design_step(quick=quick)),
        ("identification", lambda: bench_identification(quick=quick)),
        *[(f"legs {L}", (lambda L=L: bench_legs(L))) for L in legs],
        ("monte carlo", lambda: bench_monte_carlo(quick=quick)),
        ("overhead", lambda: bench_overhead(quick=quick)),
        ("start-up", lambda: bench_startup(quick=quick)),
        *[(f"shared parameters, legs {L}", (lambda L=L: bench_coupled_legs(L))) for L in legs],
    ]
    results = []
    for label, job in jobs:
        if progress:
            print(f"pmcal bench: {label} ...", file=sys.stderr, flush=True)
        out = job()
        results.extend(out if isinstance(out, list) else [out])
    return results
