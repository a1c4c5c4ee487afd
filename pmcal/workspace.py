"""Usable workspaces: where poses may be designed, measured and evaluated.

A workspace is an object with :meth:`Workspace.sample` (candidate poses for pose design),
:meth:`Workspace.contains` (is a pose usable?), :meth:`Workspace.grid` (evaluation points) and
:meth:`Workspace.describe` (what ``pmcal info`` and ``--json`` report). Plugins build theirs
from the helpers here, e.g. :func:`maximal_inscribed_disc` for planar mechanisms.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .exceptions import WorkspaceError

if TYPE_CHECKING:  # pragma: no cover
    from .model import KinematicModel
    from .parameters import ParameterSet

__all__ = ["Workspace", "DiscWorkspace", "maximal_inscribed_disc", "inscribed_radius"]


class Workspace(ABC):
    """The usable workspace of a mechanism (SI units)."""

    margin: float = 0.0

    @abstractmethod
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` candidate poses drawn in the workspace, shape ``(n, m)``."""

    @abstractmethod
    def contains(self, poses) -> np.ndarray:
        """Boolean mask ``(N,)`` of usable poses."""

    @abstractmethod
    def grid(self, n: int) -> np.ndarray:
        """About ``n`` deterministic evaluation poses covering the workspace."""

    @abstractmethod
    def describe(self) -> dict[str, Any]:
        """JSON-ready description (at least ``type`` and ``margin``)."""


@dataclass(frozen=True)
class DiscWorkspace(Workspace):
    """A disc in the plane of two pose coordinates.

    Parameters
    ----------
    center : tuple of float
        Centre (m).
    radius : float
        Radius (m).
    margin : float
        Conditioning margin it was built for.
    """

    center: tuple[float, float]
    radius: float
    margin: float = 0.0

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Uniform samples in the disc."""
        rho = self.radius * np.sqrt(rng.uniform(0.0, 1.0, n))
        t = rng.uniform(0.0, 2 * np.pi, n)
        return np.column_stack([self.center[0] + rho * np.cos(t), self.center[1] + rho * np.sin(t)])

    def contains(self, poses) -> np.ndarray:
        """Poses at most one radius from the centre (with a 1e-12 m tolerance)."""
        p = np.atleast_2d(np.asarray(poses, dtype=float))
        return np.hypot(p[:, 0] - self.center[0], p[:, 1] - self.center[1]) <= self.radius * (1 + 1e-12)

    def grid(self, n: int) -> np.ndarray:
        """Square-grid points inside the disc, about ``n`` of them."""
        k = max(3, int(np.ceil(np.sqrt(n * 4 / np.pi))))
        u = np.linspace(-self.radius, self.radius, k)
        X, Y = np.meshgrid(u, u)
        keep = X**2 + Y**2 <= self.radius**2
        return np.column_stack([X[keep] + self.center[0], Y[keep] + self.center[1]])

    def describe(self) -> dict[str, Any]:
        """``{"type": "disc", "center": [x, y], "radius": r, "margin": m}`` in metres."""
        return {"type": "disc", "center": list(map(float, self.center)), "radius": float(self.radius), "margin": self.margin}


def inscribed_radius(
    model: KinematicModel,
    params: ParameterSet,
    center,
    margin: float,
    *,
    directions: int = 180,
    r_max: float = 3.0,
    step: float = 0.02,
    tol: float = 1e-7,
) -> float:
    """Radius of the largest disc about ``center`` in which every pose is usable.

    Usable: every leg reaches it in the working mode, the conditioning index is at least
    ``margin`` (and positive), and the assembly mode is that of the centre. Found by marching
    along ``directions`` rays from the centre and bisecting the first unusable step to ``tol``.
    Returns 0 when the centre itself is unusable.
    """
    c = np.asarray(center, dtype=float)
    if not model.usable(c[None, :], params, margin, reference=c)[0]:
        return 0.0
    sign = model.assembly_sign(c, params)

    def ray_distances(t: np.ndarray) -> np.ndarray:
        u = np.column_stack([np.cos(t), np.sin(t)])
        radii = np.arange(step, r_max + step, step)
        pts = c + (radii[None, :, None] * u[:, None, :]).reshape(-1, 2)
        good = model.usable(pts, params, margin, sign=sign).reshape(t.size, radii.size)
        first_bad = np.where(good.all(axis=1), radii.size, np.argmin(good, axis=1))
        lo = np.where(first_bad > 0, radii[np.maximum(first_bad - 1, 0)], 0.0)
        hi = np.where(first_bad < radii.size, radii[np.minimum(first_bad, radii.size - 1)], np.inf)
        out = np.full(t.size, float(r_max))
        fin = np.isfinite(hi)
        lo, hi, uf = lo[fin], hi[fin], u[fin]
        while lo.size and (hi - lo).max() > tol:
            mid = 0.5 * (lo + hi)
            ok = model.usable(c + mid[:, None] * uf, params, margin, sign=sign)
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        out[fin] = lo
        return out

    t = np.linspace(0.0, 2 * np.pi, directions, endpoint=False)
    dist = ray_distances(t)
    # refine between rays around the few shortest ones (the minimum may fall between rays)
    dt = 2 * np.pi / directions
    best = float(dist.min())
    for i in np.argsort(dist)[:4]:
        fine = t[i] + np.linspace(-dt, dt, 41)
        best = min(best, float(ray_distances(fine).min()))
    return best


def maximal_inscribed_disc(
    model: KinematicModel,
    params: ParameterSet,
    margin: float,
    *,
    axis_point=(0.0, 0.0),
    axis_direction=(0.0, 1.0),
    span: tuple[float, float] = (0.0, 3.0),
    coarse: int = 21,
    directions: int = 180,
) -> DiscWorkspace:
    """The maximal inscribed workspace (MIW): the largest usable disc centred on an axis.

    The centre moves along ``axis_point + s * axis_direction`` for ``s`` in ``span``; the
    radius at each centre is :func:`inscribed_radius`. A coarse scan of ``coarse`` centres is
    refined by golden-section search around the best.

    Raises
    ------
    WorkspaceError
        When no centre on the axis is usable.
    """
    p0 = np.asarray(axis_point, float)
    d = np.asarray(axis_direction, float)
    d = d / np.linalg.norm(d)

    def radius(s: float) -> float:
        return inscribed_radius(model, params, p0 + s * d, margin, directions=directions)

    ss = np.linspace(span[0], span[1], coarse)
    rs = np.array([radius(s) for s in ss])
    if rs.max() <= 0:
        raise WorkspaceError(
            f"{model.name}: no usable pose on the symmetry axis for margin {margin}; lower the margin"
        )
    i = int(np.argmax(rs))
    a, b = ss[max(i - 1, 0)], ss[min(i + 1, coarse - 1)]
    g = (np.sqrt(5) - 1) / 2
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = radius(x1), radius(x2)
    for _ in range(40):
        if b - a < 1e-6:
            break
        if f1 >= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = radius(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = radius(x2)
    cands = [(rs[i], ss[i]), (f1, x1), (f2, x2)]
    r_best, s_best = max(cands)
    c = p0 + s_best * d
    return DiscWorkspace((float(c[0]), float(c[1])), float(r_best), float(margin))
