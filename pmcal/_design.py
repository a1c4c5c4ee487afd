"""Pose design for calibration: observability indices and Fedorov exchange.

A calibration identifies ``n`` parameters from an identification matrix ``C`` whose rows are
measured quantities. Each candidate pose contributes a block of ``b`` rows (``b = 1`` for one
leg's joint reading, ``b = n_legs`` when one pose yields every leg's reading). Choosing which
poses to measure is the "active calibration" problem of Sun & Hollerbach: pick ``n_poses``
poses from a candidate pool so that the information matrix ``M = sum_j B_j^T B_j`` is as
informative as possible.

Two criteria are offered:

``"O1"`` (or ``"D"``)
    maximise ``log det M``; at a fixed number of rows this maximises the observability index
    ``O1`` of Borm & Menq.
``"I"``
    minimise ``trace(W M^-1)`` where ``W`` is the workspace average of the positioning-error
    sensitivity ``J^T J`` (the average predicted variance of the end-effector error).

:func:`exchange_design` runs a Fedorov-type add/drop exchange whose scores are computed for
the whole pool at once with Sherman-Morrison-Woodbury updates of ``M^-1``;
:func:`naive_exchange_design` runs the same algorithm with the same random starts but rescores
every candidate from an SVD of its stacked matrix (a baseline); :func:`exhaustive_design`
enumerates every combination of a small pool.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .exceptions import DataError, IdentifiabilityError

__all__ = [
    "DesignResult",
    "observability_indices",
    "exchange_design",
    "naive_exchange_design",
    "exhaustive_design",
]

_CRITERIA = {"O1": "D", "D": "D", "I": "I"}
_RIDGE = 1e-10  # relative ridge that gets a singular random start going
_REFACTOR_EVERY = 50  # exchanges between from-scratch refactorizations of M^-1
_IMPROVE_TOL = 1e-10  # relative improvement below which an exchange does not count
_EXHAUSTIVE_MAX = 200_000
_CHUNK = 20_000


@dataclass(frozen=True)
class DesignResult:
    """The outcome of a pose design.

    Attributes
    ----------
    indices : numpy.ndarray
        Sorted (read-only) integer array of the chosen rows of the candidate pool.
    criterion : str
        The criterion optimised, ``"O1"``, ``"D"`` or ``"I"``, as requested.
    value : float
        ``log det M`` for ``"O1"``/``"D"``, ``trace(W M^-1)`` for ``"I"``, of the chosen design
        (no ridge), with ``M = sum_j B_j^T B_j``.
    observability : dict of str to float
        Observability indices ``"O1"`` .. ``"O5"`` of the chosen stacked matrix, see
        :func:`observability_indices`.
    exchanges : int
        Number of exchanges (an add followed by the drop of another pose) in the best start.
    starts : int
        Number of random starts run (0 for :func:`exhaustive_design`).
    converged : bool
        True if the best start stopped because no exchange improves the criterion, False if it
        stopped at ``max_iter``.
    history : numpy.ndarray
        Criterion value after each exchange of the best start (length ``exchanges``; computed
        with the start-up ridge while one was in use).
    """

    indices: np.ndarray
    criterion: str
    value: float
    observability: dict[str, float]
    exchanges: int
    starts: int
    converged: bool
    history: np.ndarray


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------


def _as_pool(pool: Any) -> np.ndarray:
    """Return the pool as a float (P, b, n) array, raising DataError on bad shape or values."""
    arr = np.asarray(pool, dtype=float)
    if arr.ndim == 2:
        arr = arr[:, None, :]
    if arr.ndim != 3 or 0 in arr.shape:
        raise DataError(
            f"pool has shape {np.shape(pool)}; expected (P, n) or (P, b, n) with P, b, n >= 1"
        )
    bad = ~np.isfinite(arr).all(axis=(1, 2))
    if bad.any():
        raise DataError(
            f"pool contains NaN or infinite values in candidate(s) {np.flatnonzero(bad)[:10]}; "
            "every entry must be finite"
        )
    return arr


def _canonical(criterion: Any) -> str:
    if not isinstance(criterion, str) or criterion.upper() not in _CRITERIA:
        raise DataError(f"unknown criterion {criterion!r}; expected one of 'O1', 'D', 'I'")
    return _CRITERIA[criterion.upper()]


def _check_prediction(prediction: Any, kind: str, n: int) -> np.ndarray | None:
    if kind != "I":
        return None
    if prediction is None:
        raise DataError(
            f"criterion 'I' needs prediction=W, a symmetric PSD ({n}, {n}) matrix (the workspace"
            " average of J^T J); none was given"
        )
    w = np.asarray(prediction, dtype=float)
    if w.shape != (n, n):
        raise DataError(f"prediction has shape {w.shape}; expected ({n}, {n}) for n = {n}")
    if not np.isfinite(w).all():
        raise DataError("prediction contains NaN or infinite values; every entry must be finite")
    scale = max(float(np.abs(w).max()), np.finfo(float).tiny)
    if np.abs(w - w.T).max() > 1e-10 * scale:
        raise DataError("prediction is not symmetric; expected a symmetric PSD matrix")
    w = 0.5 * (w + w.T)
    if np.linalg.eigvalsh(w)[0] < -1e-10 * scale:
        raise DataError(
            f"prediction has a negative eigenvalue {np.linalg.eigvalsh(w)[0]:.3g}; expected PSD"
        )
    return w


def _check_counts(blocks: np.ndarray, n_poses: Any) -> int:
    p, b, n = blocks.shape
    if isinstance(n_poses, bool) or not isinstance(n_poses, int | np.integer) or n_poses < 1:
        raise DataError(f"n_poses must be a positive integer; got {n_poses!r}")
    n_poses = int(n_poses)
    if n_poses > p:
        raise DataError(f"n_poses = {n_poses} is larger than the pool ({p} candidates)")
    if n_poses * b < n:
        need = -(-n // b)
        raise DataError(
            f"n_poses = {n_poses} poses of {b} row(s) give {n_poses * b} rows for n = {n} "
            f"parameters; need n_poses >= {need}"
        )
    return n_poses


def _check_fixed(fixed: Any, p: int, n_poses: int) -> np.ndarray:
    if fixed is None:
        return np.zeros(0, dtype=int)
    arr = np.asarray(fixed)
    if arr.ndim != 1 or (arr.size and not np.issubdtype(arr.dtype, np.integer)):
        raise DataError(f"fixed must be a 1-D sequence of integer pool indices; got {fixed!r}")
    arr = arr.astype(int)
    if arr.size and (arr.min() < 0 or arr.max() >= p):
        raise DataError(f"fixed indices {arr.tolist()} out of range; expected 0 <= i < {p}")
    if np.unique(arr).size != arr.size:
        raise DataError(f"fixed indices {arr.tolist()} contain duplicates; poses are distinct")
    if arr.size > n_poses:
        raise DataError(f"{arr.size} fixed poses exceed n_poses = {n_poses}")
    return arr


def _check_positive_int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise DataError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


# --------------------------------------------------------------------------------------------
# observability
# --------------------------------------------------------------------------------------------


def _indices_from_singular_values(s: np.ndarray, n_rows: int, n: int) -> dict[str, float]:
    """O1..O5 from the singular values of an (n_rows, n) matrix (numerically zero -> 0)."""
    s = np.sort(np.asarray(s, dtype=float))[::-1]
    s = np.concatenate([s, np.zeros(max(0, n - s.size))])[:n]
    smax = float(s[0])
    tol = smax * max(n_rows, n) * np.finfo(float).eps
    if smax <= 0.0 or s[-1] <= tol:  # rank deficient: s_min = 0
        return {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0}
    smin = float(s[-1])
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / math.sqrt(n_rows)),
        "O2": smin / smax,
        "O3": smin,
        "O4": smin**2 / smax,
        "O5": float(1.0 / np.sum(1.0 / s)),
    }


def observability_indices(C: Any) -> dict[str, float]:
    """Observability indices of an identification matrix.

    Parameters
    ----------
    C : array_like, shape (N, n) or (P, b, n)
        Identification matrix, or a stack of ``P`` design blocks of ``b`` rows each (reshaped to
        ``(P * b, n)``).

    Returns
    -------
    dict of str to float
        With singular values ``s_1 >= ... >= s_n`` (missing ones, when ``N < n``, are zero;
        values below the usual rank tolerance count as zero):

        - ``"O1"`` = ``(s_1 s_2 ... s_n)^(1/n) / sqrt(N)`` (Borm & Menq; computed with logs),
        - ``"O2"`` = ``s_min / s_max`` (inverse condition number),
        - ``"O3"`` = ``s_min`` (minimum singular value),
        - ``"O4"`` = ``s_min^2 / s_max`` (noise amplification index),
        - ``"O5"`` = ``1 / sum(1 / s_i)`` (0 when ``s_min = 0``).

    Raises
    ------
    DataError
        If ``C`` is not 2-D or 3-D, is empty, or holds NaN or infinite values.
    """
    arr = np.asarray(C, dtype=float)
    if arr.ndim == 3:
        arr = arr.reshape(-1, arr.shape[-1])
    if arr.ndim != 2 or 0 in arr.shape:
        raise DataError(f"C has shape {np.shape(C)}; expected (N, n) or (P, b, n), non-empty")
    if not np.isfinite(arr).all():
        raise DataError("C contains NaN or infinite values; every entry must be finite")
    s = np.linalg.svd(arr, compute_uv=False)
    return _indices_from_singular_values(s, arr.shape[0], arr.shape[1])


# --------------------------------------------------------------------------------------------
# scoring
# --------------------------------------------------------------------------------------------


def _logdet_update(blocks: np.ndarray, minv: np.ndarray, sign: int) -> np.ndarray:
    """``log det(I + sign B M^-1 B^T)`` for every block: the change of ``log det M``.

    ``sign = +1`` scores adding each block to ``M``, ``sign = -1`` removing it (``M`` must then
    contain it). Returns ``-inf`` where the updated matrix is not positive definite.
    """
    g = blocks @ minv  # (P, b, n)
    if blocks.shape[1] == 1:
        arg = 1.0 + sign * np.einsum("pi,pi->p", g[:, 0], blocks[:, 0])
        out = np.full(arg.shape, -np.inf)
        ok = arg > 0.0
        out[ok] = np.log(arg[ok])
        return out
    s = g @ blocks.transpose(0, 2, 1)
    lam = np.linalg.eigvalsh(np.eye(blocks.shape[1]) + sign * s)
    out = np.full(lam.shape[0], -np.inf)
    ok = (lam > 0.0).all(axis=1)
    out[ok] = np.log(lam[ok]).sum(axis=1)
    return out


def _trace_update(blocks: np.ndarray, minv: np.ndarray, w: np.ndarray, sign: int) -> np.ndarray:
    """Change of ``trace(W M^-1)`` when each block is added (``sign=+1``) or removed (``-1``).

    Woodbury: ``-sign * trace((I + sign S)^-1 H)`` with ``S = B M^-1 B^T`` and
    ``H = B M^-1 W M^-1 B^T``; ``+inf`` where a removal would make ``M`` singular.
    """
    g = blocks @ minv  # (P, b, n)
    gw = g @ w
    if blocks.shape[1] == 1:
        s = np.einsum("pi,pi->p", g[:, 0], blocks[:, 0])
        h = np.einsum("pi,pi->p", gw[:, 0], g[:, 0])
        arg = 1.0 + sign * s
        out = np.full(arg.shape, np.inf)
        ok = arg > 0.0
        out[ok] = -sign * h[ok] / arg[ok]
        return out
    s = g @ blocks.transpose(0, 2, 1)
    h = gw @ g.transpose(0, 2, 1)
    lam, q = np.linalg.eigh(np.eye(blocks.shape[1]) + sign * s)
    out = np.full(lam.shape[0], np.inf)
    ok = (lam > 0.0).all(axis=1)
    qhq = np.einsum("pji,pjk,pki->pi", q[ok], h[ok], q[ok])
    out[ok] = -sign * (qhq / lam[ok]).sum(axis=1)
    return out


def _stack_value(x: np.ndarray, kind: str, w: np.ndarray | None) -> np.ndarray:
    """Criterion of each stacked matrix ``x[p]`` (rows, n) from its SVD (the naive baseline)."""
    n = x.shape[-1]
    worst = -np.inf if kind == "D" else np.inf
    if x.shape[1] < n:
        return np.full(x.shape[0], worst)
    if kind == "D":
        s = np.linalg.svd(x, compute_uv=False)
        out = np.full(x.shape[0], worst)
        ok = (s > 0.0).all(axis=1)
        out[ok] = 2.0 * np.log(s[ok]).sum(axis=1)
        return out
    _, s, vt = np.linalg.svd(x, full_matrices=False)
    out = np.full(x.shape[0], worst)
    ok = (s > 0.0).all(axis=1)
    vwv = np.einsum("pij,jk,pik->pi", vt[ok], w, vt[ok])
    out[ok] = (vwv / s[ok] ** 2).sum(axis=1)
    return out


class _FastScorer:
    """Keeps ``M^-1`` up to date by Woodbury updates and scores the whole pool at once."""

    def __init__(self, blocks: np.ndarray, kind: str, w: np.ndarray | None):
        self.blocks, self.kind, self.w = blocks, kind, w
        self.n = blocks.shape[2]

    def reset(self, idx: np.ndarray, ridge: float) -> None:
        a = self.blocks[idx].reshape(-1, self.n)
        m = a.T @ a + ridge * np.eye(self.n)
        self.minv = np.linalg.inv(m)
        self.minv = 0.5 * (self.minv + self.minv.T)
        if self.kind == "D":
            self.value = float(np.linalg.slogdet(m)[1])
        else:
            self.value = float(np.sum(self.w * self.minv))

    def _values(self, idx: np.ndarray, sign: int) -> np.ndarray:
        if self.kind == "D":
            return self.value + _logdet_update(self.blocks[idx], self.minv, sign)
        return self.value + _trace_update(self.blocks[idx], self.minv, self.w, sign)

    def add_values(self, cand: np.ndarray, members: np.ndarray) -> np.ndarray:
        return self._values(cand, +1)

    def drop_values(self, removable: np.ndarray, members: np.ndarray) -> np.ndarray:
        return self._values(removable, -1)

    def _update(self, i: int, sign: int) -> None:
        bl = self.blocks[i]  # (b, n)
        g = bl @ self.minv
        a = np.eye(bl.shape[0]) + sign * (g @ bl.T)
        if self.kind == "D":
            self.value += np.linalg.slogdet(a)[1]
        self.minv = self.minv - sign * g.T @ np.linalg.solve(a, g)
        self.minv = 0.5 * (self.minv + self.minv.T)
        if self.kind == "I":
            self.value = float(np.sum(self.w * self.minv))

    def add(self, i: int, members: np.ndarray) -> None:
        self._update(i, +1)

    def drop(self, i: int, members: np.ndarray) -> None:
        self._update(i, -1)


class _NaiveScorer:
    """Rescores every candidate from the SVD of its whole stacked matrix (the baseline)."""

    def __init__(self, blocks: np.ndarray, kind: str, w: np.ndarray | None):
        self.blocks, self.kind, self.w = blocks, kind, w
        self.n = blocks.shape[2]

    def _stack(self, rows: np.ndarray) -> np.ndarray:
        """(K, k, b, n) pose blocks -> (K, k*b [+ n], n) stacked matrices with the ridge rows."""
        x = rows.reshape(rows.shape[0], -1, self.n)
        if self.ridge > 0.0:
            r = math.sqrt(self.ridge) * np.eye(self.n)
            x = np.concatenate([x, np.broadcast_to(r, (x.shape[0], self.n, self.n))], axis=1)
        return x

    def reset(self, idx: np.ndarray, ridge: float) -> None:
        self.ridge = ridge
        self._refresh(idx)

    def add_values(self, cand: np.ndarray, members: np.ndarray) -> np.ndarray:
        base = np.broadcast_to(self.blocks[members], (cand.size, *self.blocks[members].shape))
        rows = np.concatenate([base, self.blocks[cand][:, None]], axis=1)
        return _stack_value(self._stack(rows), self.kind, self.w)

    def drop_values(self, removable: np.ndarray, members: np.ndarray) -> np.ndarray:
        keep = members[None, :] != removable[:, None]  # (R, k); each row drops one member
        rest = np.stack([members[k] for k in keep])
        return _stack_value(self._stack(self.blocks[rest]), self.kind, self.w)

    def _refresh(self, members: np.ndarray) -> None:
        x = self._stack(self.blocks[members][None])
        self.value = float(_stack_value(x, self.kind, self.w)[0])

    def add(self, i: int, members: np.ndarray) -> None:
        self._refresh(members)

    def drop(self, i: int, members: np.ndarray) -> None:
        self._refresh(members)


class _LoopScorer(_NaiveScorer):
    """The naive baseline as a hand-written script does it: one SVD call per candidate."""

    def add_values(self, cand: np.ndarray, members: np.ndarray) -> np.ndarray:
        base = self.blocks[members]
        out = np.empty(cand.size)
        for j, c in enumerate(cand):
            rows = np.concatenate([base, self.blocks[c][None]], axis=0)[None]
            out[j] = _stack_value(self._stack(rows), self.kind, self.w)[0]
        return out


# --------------------------------------------------------------------------------------------
# exchange driver
# --------------------------------------------------------------------------------------------


def _ridge_for(blocks: np.ndarray, idx: np.ndarray, mean_trace: float) -> float:
    """Ridge needed to make the design's ``M`` safely invertible (0 if it already is)."""
    n = blocks.shape[2]
    a = blocks[idx].reshape(-1, n)
    m = a.T @ a
    scale = np.trace(m) / n
    if scale <= 0.0:
        scale = mean_trace / n
    if scale <= 0.0:
        scale = 1.0
    if np.linalg.eigvalsh(m)[0] >= _RIDGE * scale:
        return 0.0
    return _RIDGE * scale


def _better(a: float, b: float, kind: str) -> bool:
    """True if criterion value ``a`` beats ``b`` by more than the relative tolerance."""
    if kind == "D":
        return a > b + _IMPROVE_TOL * max(1.0, abs(b))
    return a < b - _IMPROVE_TOL * abs(b)


def _column_scale(blocks: np.ndarray) -> np.ndarray:
    """RMS of each parameter column over the pool (1 for zero columns).

    Decisions are taken on the column-equilibrated pool ``blocks / d`` (with ``W / d d^T``):
    ``log det M`` only shifts by a constant and ``trace(W M^-1)`` is unchanged, but parameters
    in different units (metres, radians, gains) no longer make ``M`` numerically singular.
    """
    d = np.sqrt(np.mean(blocks**2, axis=(0, 1)))
    d[d == 0.0] = 1.0
    return d


def _rank(a: np.ndarray) -> int:
    s = np.linalg.svd(a, compute_uv=False)
    return int(np.sum(s > s.max(initial=0.0) * max(a.shape) * np.finfo(float).eps))


def _evaluate(blocks, d, idx, kind, w_scaled):
    """Unridged value, rank, observability indices and null directions of the design ``idx``.

    Rank and value come from the SVD of the equilibrated design ``blocks[idx] / d`` (accurate
    whatever the units); the observability indices describe the original matrix.
    """
    a = blocks[idx].reshape(-1, blocks.shape[2])
    n = a.shape[1]
    _, s, vt = np.linalg.svd(a / d, full_matrices=False)
    rank = int(np.sum(s > s.max() * max(a.shape) * np.finfo(float).eps))
    if rank < n:
        value = -np.inf if kind == "D" else np.inf
    elif kind == "D":
        value = float(2.0 * (np.log(s).sum() + np.log(d).sum()))
    else:
        value = float((np.einsum("ij,jk,ik->i", vt, w_scaled, vt) / s**2).sum())
    obs = _indices_from_singular_values(np.linalg.svd(a, compute_uv=False), a.shape[0], n)
    return value, rank, obs, vt


def _run_start(scorer, blocks, idx, fixed_mask, kind, max_iter, mean_trace):
    """One add/drop exchange from the start ``idx``; returns (idx, exchanges, converged, hist)."""
    p = blocks.shape[0]
    idx = np.array(idx, dtype=int)
    ridge = _ridge_for(blocks, idx, mean_trace)
    scorer.reset(idx, ridge)
    history: list[float] = []
    exchanges, since_refactor, converged = 0, 0, False
    for _ in range(max_iter):
        in_design = np.zeros(p, dtype=bool)
        in_design[idx] = True
        cand = np.flatnonzero(~in_design)
        if cand.size == 0 or fixed_mask[idx].all():
            converged = True
            break
        old = scorer.value
        vals = scorer.add_values(cand, idx)
        c = int(cand[np.argmax(vals) if kind == "D" else np.argmin(vals)])
        members = np.append(idx, c)
        scorer.add(c, members)
        removable = members[~fixed_mask[members]]
        dv = scorer.drop_values(removable, members)
        pos = int(np.argmax(dv) if kind == "D" else np.argmin(dv))
        j = int(removable[pos])
        if j == c or not _better(float(dv[pos]), old, kind):
            scorer.drop(c, idx)
            converged = True
            break
        idx = members[members != j]
        scorer.drop(j, idx)
        exchanges += 1
        since_refactor += 1
        if ridge > 0.0:
            ridge = _ridge_for(blocks, idx, mean_trace)
            if ridge == 0.0:
                scorer.reset(idx, 0.0)
                since_refactor = 0
        if since_refactor >= _REFACTOR_EVERY:
            scorer.reset(idx, ridge)
            since_refactor = 0
        history.append(float(scorer.value))
    return idx, exchanges, converged, history


def _singular_error(blocks: np.ndarray, rank: int, vt: np.ndarray, what: str):
    p, _, n = blocks.shape
    pool_rank = _rank(blocks.reshape(-1, n))
    null = vt[-1] if vt.shape[0] == n else np.linalg.svd(blocks.reshape(-1, n))[2][-1]
    involved = np.flatnonzero(np.abs(null) > 1e-6 * np.abs(null).max())
    return IdentifiabilityError(
        f"the best {what} from {p} candidates has rank {rank} < n = {n} parameters: the "
        f"parameter combination(s) along columns {involved.tolist()} are unobservable "
        f"(the whole pool has rank {pool_rank}); add candidates that excite them, reparametrise, "
        "or hold those parameters fixed (pmcal.KinematicModel.with_fixed)"
    )


def _exchange(pool, n_poses, criterion, n_starts, seed, prediction, max_iter, fixed, scorer_cls):
    blocks = _as_pool(pool)
    p, _, n = blocks.shape
    kind = _canonical(criterion)
    w = _check_prediction(prediction, kind, n)
    n_poses = _check_counts(blocks, n_poses)
    n_starts = _check_positive_int(n_starts, "n_starts", 1)
    max_iter = _check_positive_int(max_iter, "max_iter", 0)
    fixed = _check_fixed(fixed, p, n_poses)
    fixed_mask = np.zeros(p, dtype=bool)
    fixed_mask[fixed] = True
    free = np.flatnonzero(~fixed_mask)
    d = _column_scale(blocks)
    scaled = blocks / d
    w_scaled = None if w is None else w / np.outer(d, d)
    mean_trace = float(np.sum(scaled**2) / p) * n_poses
    rng = np.random.default_rng(seed)
    scorer = scorer_cls(scaled, kind, w_scaled)
    best = None
    for _ in range(n_starts):
        start = np.concatenate([fixed, rng.choice(free, size=n_poses - fixed.size, replace=False)])
        idx, exchanges, converged, history = _run_start(
            scorer, scaled, start, fixed_mask, kind, max_iter, mean_trace
        )
        idx = np.sort(idx)
        value, rank, obs, vt = _evaluate(blocks, d, idx, kind, w_scaled)
        if best is None or (value > best[1] if kind == "D" else value < best[1]):
            best = (idx, value, rank, obs, vt, exchanges, converged, history)
    idx, value, rank, obs, vt, exchanges, converged, history = best
    if rank < n:
        raise _singular_error(scaled, rank, vt, f"design of {n_poses} poses ({n_starts} starts)")
    if kind == "D":  # back from the equilibrated pool: log det M = log det M' + 2 sum log d
        history = [h + 2.0 * float(np.log(d).sum()) for h in history]
    return _result(idx, criterion, value, obs, exchanges, n_starts, converged, history)


def _result(idx, criterion, value, obs, exchanges, starts, converged, history) -> DesignResult:
    idx = np.array(idx, dtype=int)
    hist = np.array(history, dtype=float)
    idx.flags.writeable = False
    hist.flags.writeable = False
    return DesignResult(
        indices=idx,
        criterion=str(criterion).upper(),
        value=float(value),
        observability=obs,
        exchanges=int(exchanges),
        starts=int(starts),
        converged=bool(converged),
        history=hist,
    )


# --------------------------------------------------------------------------------------------
# public designers
# --------------------------------------------------------------------------------------------

_COMMON_DOC = """
    Parameters
    ----------
    pool : array_like, shape (P, n) or (P, b, n)
        Candidate poses: each contributes a block of ``b`` rows of the identification matrix
        (``(P, n)`` means ``b = 1``).
    n_poses : int
        Number of distinct poses to choose, ``ceil(n / b) <= n_poses <= P``.
    criterion : {"O1", "D", "I"}
        ``"O1"``/``"D"``: maximise ``log det M``; ``"I"``: minimise ``trace(W M^-1)``.
    n_starts : int
        Number of random starts; the best final design wins (ties: the lowest start).
    seed : int
        Seed of ``numpy.random.default_rng`` drawing the starts.
    prediction : array_like, shape (n, n), optional
        ``W`` for criterion ``"I"`` (symmetric PSD); ignored otherwise.
    max_iter : int
        Maximum number of add/drop iterations per start.
    fixed : sequence of int, optional
        Pool indices always in the design (never dropped); they count toward ``n_poses``.

    Returns
    -------
    DesignResult

    Raises
    ------
    DataError
        On a bad pool (shape, NaN), ``n_poses``, criterion, ``prediction`` or ``fixed``.
    IdentifiabilityError
        If the best design found is rank deficient (the pool cannot observe every parameter).
"""


def exchange_design(
    pool: Any,
    n_poses: int,
    *,
    criterion: str = "O1",
    n_starts: int = 4,
    seed: int = 0,
    prediction: Any = None,
    max_iter: int = 1000,
    fixed: Any = None,
) -> DesignResult:
    """Choose calibration poses by a Fedorov add/drop exchange with Woodbury updates.

    From each random start (``n_poses`` distinct pool rows, ``fixed`` ones included), repeat:
    add the candidate that most improves the criterion, then drop the design pose whose removal
    costs least; stop when that is the pose just added (no exchange improves) or after
    ``max_iter`` iterations. Every candidate is scored at once from ``M^-1`` (rank-one /
    rank-``b`` Sherman-Morrison-Woodbury formulas), which is kept current by the same updates
    and refactorized from scratch every 50 exchanges. A singular start is regularised by a tiny
    ridge (``1e-10 trace(M) / n``) until the design becomes regular; the final design is judged
    without it. The decisions are taken on the column-equilibrated pool (each parameter column
    divided by its RMS over the pool), which leaves both criteria's rankings unchanged but keeps
    ``M`` well conditioned when parameters have very different units.
    """
    return _exchange(pool, n_poses, criterion, n_starts, seed, prediction, max_iter, fixed, _FastScorer)


def naive_exchange_design(
    pool: Any,
    n_poses: int,
    *,
    criterion: str = "O1",
    n_starts: int = 4,
    seed: int = 0,
    prediction: Any = None,
    max_iter: int = 1000,
    fixed: Any = None,
    batched: bool = True,
) -> DesignResult:
    """The exchange of :func:`exchange_design`, rescoring every candidate from scratch.

    Same starts (same random draws) and same add/drop rule, but each candidate's value is
    recomputed from the singular values of its whole stacked matrix (``log det M`` from the
    singular values, ``trace(W M^-1)`` from the SVD's ``V`` and ``s``). A baseline for
    benchmarks and tests: with the same seed it reaches the same design. ``batched=True`` (the
    default) computes the candidates' SVDs in one batched numpy call; ``batched=False`` calls
    the SVD once per candidate in a Python loop, as a hand-written script would.
    """
    scorer = _NaiveScorer if batched else _LoopScorer
    return _exchange(pool, n_poses, criterion, n_starts, seed, prediction, max_iter, fixed, scorer)


exchange_design.__doc__ += _COMMON_DOC
naive_exchange_design.__doc__ += _COMMON_DOC


def exhaustive_design(
    pool: Any, n_poses: int, *, criterion: str = "O1", prediction: Any = None
) -> DesignResult:
    """The optimal design by enumerating every combination of ``n_poses`` pool rows.

    Parameters
    ----------
    pool : array_like, shape (P, n) or (P, b, n)
        Candidate poses, as in :func:`exchange_design`.
    n_poses : int
        Number of poses to choose.
    criterion : {"O1", "D", "I"}
        As in :func:`exchange_design`.
    prediction : array_like, shape (n, n), optional
        ``W`` for criterion ``"I"``.

    Returns
    -------
    DesignResult
        ``starts = 0``, ``exchanges = 0``, ``converged = True``, empty ``history``; ties go to
        the lexicographically first combination.

    Raises
    ------
    DataError
        On bad input, or if there are more than 200,000 combinations.
    IdentifiabilityError
        If even the best combination is rank deficient.
    """
    blocks = _as_pool(pool)
    p, _, n = blocks.shape
    kind = _canonical(criterion)
    w = _check_prediction(prediction, kind, n)
    n_poses = _check_counts(blocks, n_poses)
    total = math.comb(p, n_poses)
    if total > _EXHAUSTIVE_MAX:
        raise DataError(
            f"{p} choose {n_poses} = {total} combinations exceed the exhaustive limit of "
            f"{_EXHAUSTIVE_MAX}; use exchange_design"
        )
    d = _column_scale(blocks)
    scaled = blocks / d
    w_scaled = None if w is None else w / np.outer(d, d)
    gram = np.einsum("pbi,pbj->pij", scaled, scaled)
    combos = itertools.combinations(range(p), n_poses)
    best_val, best_idx = (-np.inf if kind == "D" else np.inf), None
    while chunk := list(itertools.islice(combos, _CHUNK)):
        c = np.array(chunk, dtype=int)
        lam, q = np.linalg.eigh(gram[c].sum(axis=1))
        ok = lam[:, 0] > 0.0
        vals = np.full(c.shape[0], -np.inf if kind == "D" else np.inf)
        if kind == "D":
            vals[ok] = np.log(lam[ok]).sum(axis=1)
        else:
            qwq = np.einsum("pji,jk,pki->pi", q[ok], w_scaled, q[ok])
            vals[ok] = (qwq / lam[ok]).sum(axis=1)
        k = int(np.argmax(vals) if kind == "D" else np.argmin(vals))
        if best_idx is None or (vals[k] > best_val if kind == "D" else vals[k] < best_val):
            best_val, best_idx = vals[k], c[k]
    value, rank, obs, vt = _evaluate(blocks, d, best_idx, kind, w_scaled)
    if rank < n:
        raise _singular_error(scaled, rank, vt, f"combination of {n_poses} poses")
    return _result(best_idx, criterion, value, obs, 0, 0, True, [])
