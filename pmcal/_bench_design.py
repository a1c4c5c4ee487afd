"""Benchmark of the pose design: Woodbury-updated exchange against SVD-per-candidate rescoring."""

from __future__ import annotations

import time

import numpy as np

from ._design import exchange_design, naive_exchange_design

__all__ = ["bench_design"]


def _structured_pool(pool_size: int, n_params: int, seed: int) -> np.ndarray:
    """Rows of smooth nonlinear features of random 2-D points in [-1, 1]^2, shape (P, n)."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-1.0, 1.0, size=(2, pool_size))
    feats = [
        np.ones_like(x), x, y, x**2, x * y, np.sin(np.pi * x), y**2, np.cos(np.pi * y),
        x**2 * y, np.sin(np.pi * (x + y)), np.exp(0.5 * x) * y, np.cos(2.0 * x - y),
    ]
    k = 1
    while len(feats) < n_params:  # further smooth features for larger parameter counts
        feats.append(np.sin(k * x + (k + 1) * y + 0.3 * k))
        k += 1
    return np.stack(feats[:n_params], axis=1)


def bench_design(
    pool_size: int = 3000, n_params: int = 6, n_poses: int = 18, seed: int = 0, quick: bool = False
) -> dict:
    """Time :func:`~pmcal._design.exchange_design` against the naive rescoring baseline.

    Parameters
    ----------
    pool_size : int
        Number of candidate poses (rows) in the structured random pool.
    n_params : int
        Number of parameters (columns).
    n_poses : int
        Number of poses to choose.
    seed : int
        Seed for the pool and for the starts (both designers get the same starts).
    quick : bool
        Use a pool of 500 candidates and a single start.

    Returns
    -------
    list of dict
        Two entries (against the batched-SVD and the Python-loop baselines), each with
        ``name``, ``baseline``, ``ratio`` (baseline time / fast time, both measured here with
        ``time.perf_counter``) and ``detail`` (both times, both final O1 values and whether the
        designs are equal).
    """
    if quick:
        pool_size = min(pool_size, 500)
    n_starts = 1 if quick else 4
    pool = _structured_pool(pool_size, n_params, seed)
    kwargs = dict(criterion="O1", n_starts=n_starts, seed=seed)

    t0 = time.perf_counter()
    fast = exchange_design(pool, n_poses, **kwargs)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    naive = naive_exchange_design(pool, n_poses, **kwargs)
    t_naive = time.perf_counter() - t0
    t0 = time.perf_counter()
    loop = naive_exchange_design(pool, n_poses, batched=False, **kwargs)
    t_loop = time.perf_counter() - t0

    same = bool(np.array_equal(fast.indices, naive.indices))
    same_loop = bool(np.array_equal(fast.indices, loop.indices))
    head = (
        f"pool {pool_size} x {n_params}, {n_poses} poses, {n_starts} start(s): "
        f"fast {t_fast:.4f} s (O1 = {fast.observability['O1']:.6g}, {fast.exchanges} exchanges), "
    )
    return [
        {
            "name": "pose design: exchange with rank-one updates",
            "baseline": "naive exchange, batched SVD of every candidate",
            "ratio": t_naive / t_fast,
            "detail": head + f"naive batched {t_naive:.4f} s (O1 = {naive.observability['O1']:.6g}, "
            f"{naive.exchanges} exchanges); designs equal: {same}",
        },
        {
            "name": "pose design: exchange with rank-one updates (whole design)",
            "baseline": "naive exchange, SVD per candidate in a Python loop",
            "ratio": t_loop / t_fast,
            "detail": head + f"naive loop {t_loop:.4f} s (O1 = {loop.observability['O1']:.6g}, "
            f"{loop.exchanges} exchanges); designs equal: {same_loop}",
        },
    ]
