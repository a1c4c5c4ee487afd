"""Identification: the inverse-calibration least squares of one leg, or of several legs stacked.

Eq. 5 of the paper: find ``phi`` minimising ``sum_j || q_hat_j - g(r_hat_j, phi) ||^2`` where
``g`` is the leg's inverse kinematics, ``r_hat`` the measured poses and ``q_hat`` the measured
joint readings. Solved by the paper's Gauss-Newton iteration (Eq. 14, computed by a QR-based
least-squares solve rather than by forming ``(C^T C)^-1``) or by scipy's Levenberg-Marquardt
with the analytic Jacobian.

Errors in variables: the measured pose is noisy too, so the residual of a pose has covariance
``S = sigma_q^2 I + G Sigma_r G^T`` (``G = dq/dr``). Ordinary least squares (the paper) ignores
it; the weighted (generalised) estimator whitens each pose's residuals by ``S^-1/2``. Either way
the reported covariance is the one that follows from that noise model (the sandwich formula for
ordinary least squares), and the Cramér-Rao bound of the design is ``(C^T S^-1 C)^-1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ._model import KinematicModel
from ._types import NoiseModel
from .exceptions import DataError, IdentifiabilityError, NotFittedError, UnreachablePoseError

__all__ = [
    "IdentifiabilityReport",
    "IdentificationResult",
    "identifiability",
    "identify",
    "identify_batch",
    "predicted_covariance",
    "LegIdentifier",
    "METHODS",
]

METHODS = ("gauss-newton", "levenberg-marquardt")


@dataclass(frozen=True)
class IdentifiabilityReport:
    """Rank and conditioning of an identification matrix, with its weak directions named.

    Attributes
    ----------
    rank : int
        Numerical rank of the column-scaled identification matrix.
    n_parameters : int
    condition : float
        Condition number of the column-scaled matrix (inf when rank deficient).
    singular_values : tuple of float
        Of the column-scaled matrix, descending.
    weak_directions : tuple of str
        Each unidentifiable or nearly dependent parameter combination, written out
        (``"0.71*leg1.l - 0.71*leg1.L (s/s_max = 3e-17)"``).
    identifiable : bool
        Full rank and condition below the limit.
    """

    rank: int
    n_parameters: int
    condition: float
    singular_values: tuple[float, ...]
    weak_directions: tuple[str, ...]
    identifiable: bool

    def __str__(self) -> str:
        head = f"rank {self.rank} of {self.n_parameters}, condition {self.condition:.3g}"
        if not self.weak_directions:
            return head
        return (head + "; unidentifiable or nearly dependent combinations (directions along which the "
                "measurements do not change): " + "; ".join(self.weak_directions))

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "rank": self.rank,
            "n_parameters": self.n_parameters,
            "condition": self.condition if np.isfinite(self.condition) else None,
            "weak_directions": list(self.weak_directions),
            "identifiable": self.identifiable,
        }


def identifiability(C: np.ndarray, names: Sequence[str], *, cond_limit: float = 1e8) -> IdentifiabilityReport:
    """Analyse an identification matrix ``C`` (rows: residuals, columns: parameters).

    Columns are scaled to unit norm first, so the verdict does not depend on units.

    Parameters
    ----------
    C : ndarray, shape (N, n)
    names : sequence of str
        Parameter names, for the report.
    cond_limit : float
        Condition number above which the problem counts as nearly rank deficient.
    """
    C = np.asarray(C, float)
    n = C.shape[1]
    norms = np.linalg.norm(C, axis=0)
    zero = norms == 0
    scaled = C / np.where(zero, 1.0, norms)
    if C.shape[0] == 0:
        s, Vt = np.zeros(n), np.eye(n)
    else:
        _, s, Vt = np.linalg.svd(scaled, full_matrices=True)
        s = np.concatenate([s, np.zeros(n - s.size)])
    smax = s[0] if s.size and s[0] > 0 else 1.0
    rel = s / smax
    rank = int(np.sum(rel > max(C.shape) * np.finfo(float).eps * 10)) if C.shape[0] else 0
    cond = float(smax / s[-1]) if s[-1] > 0 and rank == n else float("inf")
    weak = []
    for i in range(n):
        if rel[i] < 1.0 / cond_limit or zero.any() and i >= n - int(zero.sum()):
            v = Vt[i]
            order = np.argsort(-np.abs(v))
            terms = [f"{v[j]:+.3g}*{names[j]}" for j in order if abs(v[j]) >= 0.05 * np.abs(v).max()]
            weak.append(" ".join(terms) + f" (s/s_max = {rel[i]:.1e})")
    for j in np.flatnonzero(zero):
        msg = f"{names[j]} has no effect on any residual"
        if msg not in weak:
            weak.insert(0, msg)
    ok = rank == n and cond <= cond_limit
    return IdentifiabilityReport(rank, n, cond, tuple(map(float, s)), tuple(weak), ok)


@dataclass(frozen=True)
class IdentificationResult:
    """Outcome of an identification (one leg, or several legs stacked).

    Attributes
    ----------
    legs : tuple of str
        The legs identified, in the order of the parameter vector.
    parameter_names : tuple of str
        ``"<leg>.<parameter>"`` for every entry of ``x``.
    x : ndarray, shape (n_legs_sel * n_params,)
        Identified parameters.
    x0 : ndarray
        Starting (nominal) parameters.
    cov : ndarray
        Parameter covariance implied by the stated noise model.
    std : ndarray
        Standard errors, ``sqrt(diag(cov))``.
    corr : ndarray
        Correlation matrix.
    crb : ndarray
        Cramér-Rao bound of the design (the covariance of the best unbiased estimator).
    success : bool
        Whether the solver converged.
    status : str
        Why it stopped.
    iterations : int
    cost : float
        Half the sum of squared (whitened, if weighted) residuals at the solution.
    residuals : ndarray, shape (N, n_legs_sel)
        Joint-space residuals ``q_hat - g(r_hat, x)`` (rad or m).
    chi2_dof : float
        Sum of squared noise-whitened residuals over degrees of freedom: about 1 when the
        stated noise is right.
    outliers : ndarray of int
        Rows whose whitened residual exceeds 4 (probable outliers).
    identifiability : IdentifiabilityReport
    n_poses : int
    regressor_shape : tuple of int
        Shape of the stacked identification matrix (rows, parameters).
    method : str
    weighted : bool
    fixed : tuple of str
        Parameter names (without the leg) held at their starting values: not identified, zero
        variance (:meth:`pmcal.KinematicModel.with_fixed`).
    """

    legs: tuple[str, ...]
    parameter_names: tuple[str, ...]
    x: np.ndarray
    x0: np.ndarray
    cov: np.ndarray
    std: np.ndarray
    corr: np.ndarray
    crb: np.ndarray
    success: bool
    status: str
    iterations: int
    cost: float
    residuals: np.ndarray
    chi2_dof: float
    outliers: np.ndarray
    identifiability: IdentifiabilityReport
    n_poses: int
    regressor_shape: tuple[int, int]
    method: str
    weighted: bool
    C: np.ndarray = field(repr=False, default=None)
    fixed: tuple[str, ...] = ()

    def leg_values(self, i: int) -> np.ndarray:
        """Identified parameters of the ``i``-th identified leg."""
        n = len(self.x) // len(self.legs)
        return self.x[i * n : (i + 1) * n]


def _noise_vectors(model: KinematicModel, noise: NoiseModel) -> tuple[np.ndarray, float]:
    sp = np.broadcast_to(np.asarray(noise.pose, float), (model.n_pose,)).astype(float)
    return sp, float(noise.joint)


def _embed(a: np.ndarray, free: np.ndarray, size: int) -> np.ndarray:
    """A stack ``(..., n_free, n_free)`` of matrices over the free parameters, placed among ``size``.

    Rows and columns of the fixed parameters are zero.
    """
    out = np.zeros((*a.shape[:-2], size, size))
    out[..., free[:, None], free[None, :]] = a
    return out


class _Problem:
    """Residuals, Jacobians and noise covariance of an identification problem."""

    def __init__(self, model, legs, poses, q, noise, weighted):
        self.model = model
        self.legs = legs
        self.poses = poses
        self.q = q
        self.weighted = weighted
        self.sp, self.sq = _noise_vectors(model, noise)
        self.n = model.n_params
        self.N = poses.shape[0]
        self.L = len(legs)

    def evaluate(self, x: np.ndarray):
        """Residuals (N, L), C (N, L, n) per leg, noise covariance S (N, L, L)."""
        N, L, n = self.N, self.L, self.n
        e = np.empty((N, L))
        C = np.empty((N, L, n))
        G = np.empty((N, L, self.model.n_pose))
        for i, k in enumerate(self.legs):
            phi = x[i * n : (i + 1) * n]
            qp, Ci, Gi = self.model.leg_jacobians(k, self.poses, phi)
            e[:, i] = self.q[:, i] - qp
            C[:, i, :] = Ci
            G[:, i, :] = Gi
        S = self.sq**2 * np.eye(L)[None] + np.einsum("nim,m,njm->nij", G, self.sp**2, G)
        return e, C, S

    def stacked(self, C: np.ndarray) -> np.ndarray:
        """Block-diagonal stacking: (N, L, n) -> (N, L, L*n)."""
        N, L, n = C.shape
        A = np.zeros((N, L, L * n))
        for i in range(L):
            A[:, i, i * n : (i + 1) * n] = C[:, i, :]
        return A

    def whitener(self, S: np.ndarray) -> np.ndarray:
        """W (N, L, L) with W S W^T = I (inverse Cholesky factor)."""
        Lc = np.linalg.cholesky(S)
        return np.linalg.inv(Lc)


def identify(
    model: KinematicModel,
    legs: Sequence[int | str],
    poses,
    joints,
    initial,
    *,
    method: str = "gauss-newton",
    weighted: bool = False,
    noise: NoiseModel | None = None,
    max_iter: int = 50,
    xtol: float = 1e-12,
    cond_limit: float = 1e8,
) -> IdentificationResult:
    """Identify the parameters of one or several legs from measured poses and joint readings.

    With several legs the problem is solved stacked (the traditional method: one
    ``(N L) x (n L)`` system); with one leg it is the divide-and-conquer subproblem.

    Parameters
    ----------
    model : KinematicModel
    legs : int, str or sequence of them
        The leg, or the legs identified together.
    poses : array_like, shape (N, m)
        Measured poses (SI units).
    joints : array_like, shape (N, len(legs))
        Measured joint readings of those legs.
    initial : array_like, shape (len(legs), n_params)
        Starting values (usually the nominal parameters).
    method : {"gauss-newton", "levenberg-marquardt"}
    weighted : bool
        Use the errors-in-variables weights ``S^-1`` (generalised least squares).
    noise : NoiseModel, optional
        Stated measurement noise; default the mechanism's.
    max_iter : int
    xtol : float
        Stop when the step is below ``xtol * (1 + ||x||)``.
    cond_limit : float
        Refuse problems whose column-scaled condition number exceeds this.

    Raises
    ------
    IdentifiabilityError
        When the design leaves a parameter combination unobservable (the report names it).
    UnreachablePoseError
        When a measured pose is out of a leg's reach for the current estimate.
    DataError
        On inconsistent shapes or too few poses.
    """
    if method not in METHODS:
        raise DataError(f"unknown identification method {method!r}; choose one of {list(METHODS)}")
    if isinstance(legs, (int, str, np.integer)):  # one leg
        legs = [legs]
    legs = [model.leg_index(k) for k in legs]
    poses = np.asarray(poses, float)
    if poses.ndim != 2 or poses.shape[1] != model.n_pose:
        raise DataError(f"poses must have shape (N, {model.n_pose}) {list(model.pose_names)}, got {poses.shape}")
    joints = np.asarray(joints, float)
    if joints.size != poses.shape[0] * len(legs):
        raise DataError(
            f"joint readings must have shape ({poses.shape[0]}, {len(legs)}): one per pose and identified leg, "
            f"got {joints.shape}"
        )
    joints = joints.reshape(poses.shape[0], len(legs))
    x0 = np.asarray(initial, float).reshape(-1)
    n = model.n_params
    if x0.size != n * len(legs):
        raise DataError(f"initial values: expected {len(legs)} x {n} parameters, got {x0.size}")
    if poses.shape[0] < n:
        names = ", ".join(model.legs[k] for k in legs)
        raise DataError(
            f"leg(s) {names}: {poses.shape[0]} poses cannot identify {n} parameters per leg; "
            f"measure at least {n} (two to three times as many is the rule of thumb)"
        )
    noise = noise or model.spec.noise
    sp, sq = _noise_vectors(model, noise)
    if np.any(sp < 0) or sq < 0:
        raise DataError(f"noise standard deviations must be >= 0, got pose {noise.pose}, joint {noise.joint}")
    noiseless = sq == 0 and not np.any(sp)
    if weighted and sq == 0:
        raise DataError(
            "the weighted estimator needs a positive joint-reading noise (its weights are 1 / variance); "
            f"got joint sigma {sq}: state the noise, or use ordinary least squares"
        )
    prob = _Problem(model, legs, poses, joints, noise, weighted)
    all_names = tuple(f"{model.legs[k]}.{p}" for k in legs for p in model.parameter_names)
    # fixed parameters (model.fixed) keep their initial values: the unknowns z are the free entries of x
    free = np.flatnonzero(np.tile(model.free, len(legs)))
    names = tuple(all_names[i] for i in free)

    def full(z):
        x = x0.copy()
        x[free] = z
        return x

    def linear_system(z):
        e, C, S = prob.evaluate(full(z))
        A = prob.stacked(C)[:, :, free]
        if weighted:
            W = prob.whitener(S)
            return np.einsum("nij,nj->ni", W, e).reshape(-1), np.einsum("nij,njk->nik", W, A).reshape(-1, z.size), (e, C, S, A)
        return e.reshape(-1), A.reshape(-1, z.size), (e, C, S, A)

    # refuse an unobservable design before iterating
    _, A0, _ = linear_system(x0[free])
    report = identifiability(A0, names, cond_limit=cond_limit)
    if not report.identifiable:
        raise IdentifiabilityError(
            f"{model.name}, leg(s) {', '.join(model.legs[k] for k in legs)}: the identification "
            f"matrix at {poses.shape[0]} poses is {'rank deficient' if report.rank < report.n_parameters else 'ill conditioned'}: {report}",
            report=report,
        )

    x = x0[free].copy()
    status, success, it = "maximum number of iterations reached", False, 0
    if method == "gauss-newton":
        for it in range(1, max_iter + 1):  # noqa: B007 (the count is reported)
            b, A, _ = linear_system(x)
            step = np.linalg.lstsq(A, b, rcond=None)[0]
            if not np.isfinite(step).all():
                status = "diverged: non-finite Gauss-Newton step"
                break
            x = x + step
            if np.linalg.norm(step) <= xtol * (1.0 + np.linalg.norm(x)):
                status, success = f"converged: step below xtol={xtol:g}", True
                break
    else:
        from scipy.optimize import least_squares

        def fun(xx):
            return linear_system(xx)[0]

        def jac(xx):
            return -linear_system(xx)[1]

        sol = least_squares(fun, x, jac=jac, method="lm", xtol=xtol, ftol=1e-15, gtol=1e-15, max_nfev=max_iter * 10)
        x, it, success = sol.x, int(sol.nfev), bool(sol.success)
        status = ("converged: " if success else "not converged: ") + str(sol.message)

    b, A, (e, C, S, Ast) = linear_system(x)
    N, L = e.shape
    report = identifiability(A, names, cond_limit=cond_limit)
    if noiseless:
        # a stated noise of zero: the estimate is exact to first order, no covariance to speak of
        cov = crb = np.zeros((x.size, x.size))
        std = np.zeros(x.size)
        corr = np.full((x.size, x.size), np.nan)
        white = np.zeros_like(e)
    else:
        W = prob.whitener(S)
        Aw = np.einsum("nij,njk->nik", W, Ast).reshape(-1, x.size)
        crb = np.linalg.inv(Aw.T @ Aw)
        if weighted:
            cov = crb
        else:
            Araw = Ast.reshape(-1, x.size)
            H = np.linalg.inv(Araw.T @ Araw)
            # sandwich: H A^T S A H with S block diagonal per pose
            meat = np.einsum("nip,nij,njq->pq", Ast, S, Ast)
            cov = H @ meat @ H
        std = np.sqrt(np.diag(cov))
        corr = cov / np.outer(std, std)
        white = np.einsum("nij,nj->ni", W, e)
    dof = max(N * L - x.size, 1)
    chi2 = float("nan") if noiseless else float((white**2).sum() / dof)
    outliers = np.flatnonzero(np.abs(white).max(axis=1) > 4.0)
    regressor_shape = (N * L, x.size)
    if free.size < x0.size:  # back to every parameter: fixed ones have no variance
        cov, crb, corr = (_embed(a, free, x0.size) for a in (cov, crb, corr))
        std = np.sqrt(np.diag(cov))
    x = full(x)
    return IdentificationResult(
        legs=tuple(model.legs[k] for k in legs),
        parameter_names=all_names,
        x=x,
        x0=x0,
        cov=cov,
        std=std,
        corr=corr,
        crb=crb,
        success=success,
        status=status,
        iterations=it,
        cost=0.5 * float(b @ b),
        residuals=e,
        chi2_dof=chi2,
        outliers=outliers,
        identifiability=report,
        n_poses=N,
        regressor_shape=regressor_shape,
        method=method,
        weighted=weighted,
        C=C,
        fixed=tuple(model.fixed),
    )


class LegIdentifier:
    """Identify one leg's parameters, in scikit-learn's estimator shape.

    Parameters
    ----------
    model : KinematicModel
    leg : int or str
    method, weighted, noise, max_iter, xtol, cond_limit
        As in :func:`identify`.

    Attributes
    ----------
    params_ : ndarray
        Identified parameters (after :meth:`fit`).
    std_ : ndarray
        Their standard errors.
    result_ : IdentificationResult
        Everything else.
    """

    def __init__(self, model: KinematicModel, leg: int | str, *, method: str = "gauss-newton",
                 weighted: bool = False, noise: NoiseModel | None = None, max_iter: int = 50,
                 xtol: float = 1e-12, cond_limit: float = 1e8):
        self.model = model
        self.leg = leg
        self.method = method
        self.weighted = weighted
        self.noise = noise
        self.max_iter = max_iter
        self.xtol = xtol
        self.cond_limit = cond_limit

    def fit(self, poses, joints, initial=None) -> LegIdentifier:
        """Identify from measured poses ``(N, m)`` and this leg's joint readings ``(N,)``."""
        k = self.model.leg_index(self.leg)
        x0 = self.model.nominal.array[k] if initial is None else initial
        self.result_ = identify(
            self.model, [k], poses, np.asarray(joints, float).reshape(-1, 1), np.asarray(x0).reshape(1, -1),
            method=self.method, weighted=self.weighted, noise=self.noise, max_iter=self.max_iter,
            xtol=self.xtol, cond_limit=self.cond_limit,
        )
        return self

    def _check(self) -> IdentificationResult:
        if not hasattr(self, "result_"):
            raise NotFittedError("this LegIdentifier is not fitted yet; call fit(poses, joints) first")
        return self.result_

    @property
    def params_(self) -> np.ndarray:
        """Identified parameters."""
        return self._check().x

    @property
    def std_(self) -> np.ndarray:
        """Standard errors of the identified parameters."""
        return self._check().std


# re-exported for callers that catch it around identify()
UnreachablePoseError = UnreachablePoseError


def identify_batch(
    model: KinematicModel,
    leg: int | str,
    poses,
    joints,
    initial,
    *,
    weighted: bool = False,
    noise: NoiseModel | None = None,
    max_iter: int = 50,
    xtol: float = 1e-12,
    cond_limit: float = 1e8,
) -> dict[str, np.ndarray]:
    """Identify one leg in many independent experiments at once (vectorized Gauss-Newton).

    The same estimator as :func:`identify` for one leg, run on ``T`` data sets together: the
    leg's Jacobians for every trial are evaluated in one call and the Gauss-Newton steps are
    solved by a batched QR factorisation. Used by Monte Carlo studies.

    Parameters
    ----------
    model : KinematicModel
    leg : int or str
    poses : array_like, shape (T, N, m)
        Measured poses of each trial.
    joints : array_like, shape (T, N)
        The leg's measured joint readings.
    initial : array_like, shape (n_params,)
    weighted, noise, max_iter, xtol, cond_limit
        As in :func:`identify`.

    Returns
    -------
    dict
        ``x`` (T, n), ``std`` (T, n), ``crb`` (T, n, n), ``cov`` (T, n, n),
        ``iterations`` (T,), ``success`` (T,).

    Raises
    ------
    IdentifiabilityError
        When the first trial's identification matrix is rank deficient or ill conditioned.
    """
    k = model.leg_index(leg)
    poses = np.asarray(poses, float)
    T, N, m = poses.shape
    joints = np.asarray(joints, float).reshape(T, N)
    n = model.n_params
    if N < n:
        raise DataError(f"leg {model.legs[k]}: {N} poses cannot identify {n} parameters")
    noise = noise or model.spec.noise
    sp, sq = _noise_vectors(model, noise)
    if weighted and sq == 0:
        raise DataError("the weighted estimator needs a positive joint-reading noise (its weights are 1 / variance)")
    flat = poses.reshape(T * N, m)
    x = np.tile(np.asarray(initial, float).reshape(n), (T, 1))
    active = np.ones(T, bool)
    iterations = np.zeros(T, int)
    free = np.flatnonzero(model.free)  # fixed parameters keep their initial values

    def system(x):
        q, C, G = model.leg_jacobians(k, flat, np.repeat(x, N, axis=0))
        e = joints - q.reshape(T, N)
        C = C.reshape(T, N, n)[:, :, free]
        S = sq**2 + np.einsum("tnm,m->tn", G.reshape(T, N, m) ** 2, sp**2)
        return e, C, S

    e, C, S = system(x)
    report = identifiability(C[0], [f"{model.legs[k]}.{model.parameter_names[j]}" for j in free], cond_limit=cond_limit)
    if not report.identifiable:
        raise IdentifiabilityError(f"{model.name}, leg {model.legs[k]}: {report}", report=report)
    for it in range(1, max_iter + 1):
        w = 1.0 / np.sqrt(S) if weighted else np.ones_like(S)
        Q, R = np.linalg.qr(C * w[..., None])
        step = np.linalg.solve(R, np.einsum("tnp,tn->tp", Q, e * w)[..., None])[..., 0]
        step[~active] = 0.0
        x[:, free] += step
        iterations[active] = it
        active &= ~(np.linalg.norm(step, axis=1) <= xtol * (1.0 + np.linalg.norm(x, axis=1)))
        if not active.any():
            break
        e, C, S = system(x)
    e, C, S = system(x)
    if sq == 0 and not np.any(sp):
        zeros = np.zeros((T, n, n))
        return {"x": x, "std": np.zeros((T, n)), "crb": zeros, "cov": zeros, "iterations": iterations, "success": ~active}
    crb = np.linalg.inv(np.einsum("tnp,tn,tnq->tpq", C, 1.0 / S, C))
    if weighted:
        cov = crb
    else:
        H = np.linalg.inv(np.einsum("tnp,tnq->tpq", C, C))
        cov = H @ np.einsum("tnp,tn,tnq->tpq", C, S, C) @ H
    if free.size < n:  # back to every parameter: fixed ones have no variance
        cov, crb = _embed(cov, free, n), _embed(crb, free, n)
    std = np.sqrt(np.einsum("tpp->tp", cov))
    return {"x": x, "std": std, "crb": crb, "cov": cov, "iterations": iterations, "success": ~active}


def predicted_covariance(
    model: KinematicModel,
    leg: int | str,
    poses,
    *,
    params=None,
    weighted: bool = False,
    noise: NoiseModel | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Covariance a design will give one leg's parameters, before anything is measured.

    From the identification Jacobian ``C`` and the errors-in-variables noise
    ``S = sigma_q^2 + G Sigma_r G^T`` at the designed poses: the sandwich
    ``(C^T C)^-1 C^T S C (C^T C)^-1`` for ordinary least squares, ``(C^T S^-1 C)^-1`` (the
    Cramér-Rao bound) for the weighted estimator.

    Parameters
    ----------
    model : KinematicModel
    leg : int or str
    poses : array_like, shape (N, m)
        The designed poses.
    params : array_like, shape (n_params,), optional
        The leg's parameters (default nominal).
    weighted : bool
    noise : NoiseModel, optional
        Default the mechanism's.

    Returns
    -------
    cov : ndarray, shape (n_params, n_params)
        Predicted covariance of the estimator.
    crb : ndarray, shape (n_params, n_params)
        Cramér-Rao bound of the design.
    """
    k = model.leg_index(leg)
    phi = model.nominal.array[k] if params is None else np.asarray(params, float)
    _, C, G = model.leg_jacobians(k, poses, phi)
    free = np.flatnonzero(model.free)
    C = C[:, free]
    sp, sq = _noise_vectors(model, noise or model.spec.noise)
    S = sq**2 + (G**2 * sp**2).sum(axis=1)
    crb = np.linalg.inv(C.T @ (C / S[:, None]))
    if weighted:
        cov = crb
    else:
        H = np.linalg.inv(C.T @ C)
        cov = H @ (C.T @ (C * S[:, None])) @ H
    if free.size < model.n_params:  # fixed parameters: no variance
        cov, crb = _embed(cov, free, model.n_params), _embed(crb, free, model.n_params)
    return cov, crb
