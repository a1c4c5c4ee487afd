"""The Gough-Stewart platform's usable workspace: a pose box filtered by strokes and conditioning.

The box is a product of intervals of the six pose coordinates ``(x, y, z, a, b, c)`` (m, m, m,
rad, rad, rad). A pose of the box is *usable* when, for the parameters the workspace was built
for (the nominal ones),

* every leg reaches it in the working mode (always true for the closed-form UPS inverse),
* every leg's joint reading ``q = (length - rho0) / g`` (m) lies within the leg's joint limits
  (:attr:`pmcal.LegData.joint_limits`; the leg length ``rho0 + g q`` within the stroke),
* the *homogenised* conditioning index is at least the margin, and
* the assembly mode (sign of ``det df/dr``) is that of the neutral pose.

Homogenised conditioning
------------------------
The framework's :meth:`pmcal.KinematicModel.conditioning` is the inverse condition number of
``G = dq/dr``, whose first three columns are dimensionless (m/m) and last three are in m/rad.
Its value then depends on the unit chosen for the angles and, for a 6-DOF platform, mostly
measures the ratio of the platform size to one metre. Here the orientation columns are divided
by a characteristic length ``L`` (m; by default the platform radius), i.e. the orientation is
measured as the arc length ``L * angle`` (m) swept by a platform joint. The index
``1 / cond(G diag(1, 1, 1, 1/L, 1/L, 1/L))`` is dimensionless, lies in ``[0, 1]``, and is the one
compared with the margin. :meth:`GoughWorkspace.conditioning` returns it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

import pmcal
from pmcal import WorkspaceError
from pmcal.geometry import inverse_condition
from pmcal.geometry import rotation_rpy as rotation

if TYPE_CHECKING:  # pragma: no cover
    from pmcal import ParameterSet, WorkspaceContext

__all__ = ["GoughWorkspace"]

#: Squarings of the normalised Gram matrix bounding its largest eigenvalue in
#: :func:`_conditioned` (3: the bound uses the 8th power, tight to about 0.2 % here).
_SQUARINGS = 3
#: Relative widening of the eigenvalue bounds of :func:`_conditioned`, far above the rounding of
#: the Cholesky test (about 1e-14 of the largest eigenvalue) for margins of at least
#: :data:`_FAST_MIN_MARGIN`.
_BOUND_RTOL = 1e-6
#: Below this margin :func:`_conditioned` compares the SVD index directly: the squared singular
#: values of the Gram matrix no longer resolve the threshold.
_FAST_MIN_MARGIN = 1e-3


def _positive_definite(S: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Mask ``(N,)``: ``S - shift I`` is positive definite, by a vectorised Cholesky factorisation.

    ``S`` is a stack ``(N, n, n)`` of symmetric matrices, ``shift`` ``(N,)``. NaN gives False.
    """
    n = S.shape[1]
    L: list[list[np.ndarray]] = [[] for _ in range(n)]  # L[i][k], k <= i, arrays (N,)
    ok = np.ones(S.shape[0], bool)
    with np.errstate(all="ignore"):
        for j in range(n):
            d = S[:, j, j] - shift
            for k in range(j):
                d = d - L[j][k] * L[j][k]
            ok &= d > 0
            ljj = np.sqrt(np.where(d > 0, d, 1.0))
            for i in range(j + 1, n):
                e = S[:, i, j]
                for k in range(j):
                    e = e - L[i][k] * L[j][k]
                L[i].append(e / ljj)
            L[j].append(ljj)
    return ok


def _conditioned(G: np.ndarray, margin: float) -> np.ndarray:
    """Mask ``(N,)`` of ``s_min / s_max >= margin`` and ``s_min > 0`` for a stack ``(N, 6, 6)``.

    The same decision as comparing :func:`pmcal.geometry.inverse_condition` with ``margin``, at a fraction of
    the cost of the SVD: with ``M = G^T G`` and ``t = tr M``, ``lambda_max(M)`` lies between the
    Rayleigh quotient ``rho`` of ``v = (M / t)^8 1`` and ``t tr((M / t)^8)^(1/8)`` (both within
    0.2 % here, widened by :data:`_BOUND_RTOL`). ``M - margin^2 upper I`` positive definite
    proves the inequality; ``M - margin^2 rho I`` not positive definite disproves it; the few
    poses in between, and every pose for margins below :data:`_FAST_MIN_MARGIN`, get the SVD.
    """
    if G.shape[0] == 0:
        return np.zeros(0, bool)
    if margin < _FAST_MIN_MARGIN:
        c = inverse_condition(G)
        return (c >= margin) & (c > 0)
    with np.errstate(all="ignore"):
        M = np.matmul(G.transpose(0, 2, 1), G)
        t = np.trace(M, axis1=1, axis2=2)
        P = M / t[:, None, None]
        for _ in range(_SQUARINGS):
            P = np.matmul(P, P)
        upper = t * np.trace(P, axis1=1, axis2=2) ** (1.0 / 2**_SQUARINGS) * (1 + _BOUND_RTOL)
        v = P.sum(axis=2)
        vv = np.einsum("ni,ni->n", v, v)
        rho = np.einsum("ni,nij,nj->n", v, M, v) / vv * (1 - _BOUND_RTOL)
        rho = np.where(np.isfinite(rho), rho, 0.0)
    m2 = margin * margin
    ok = _positive_definite(M, m2 * upper)
    unsure = np.flatnonzero(~ok & _positive_definite(M, m2 * rho))
    if unsure.size:
        c = inverse_condition(G[unsure])
        ok[unsure] = (c >= margin) & (c > 0)
    return ok


class GoughWorkspace(pmcal.BoxWorkspace):
    """A box of poses restricted to the usable ones (see the module docstring).

    A :class:`pmcal.BoxWorkspace` whose usability test is a closed-form numpy kernel of the UPS
    legs, with the framework's joint limits.

    Parameters
    ----------
    model : pmcal.WorkspaceContext
        The workspace callback's context (or a model) of the Gough-Stewart mechanism.
    params : pmcal.ParameterSet, optional
        The parameters the workspace is built for; default the nominal ones.
    lower, upper : sequence of float, optional
        Bounds of the box, one per pose coordinate ``(x, y, z, a, b, c)`` in (m, m, m, rad, rad,
        rad); inclusive. Default (and always, when it is set) the spec's ``workspace_bounds``.
    length_limits : sequence of (float, float), optional
        Per leg, a minimum and maximum leg length ``rho0 + g q`` (m) enforced besides the joint
        limits (the plugin states its strokes as joint limits and passes none).
    margin : float, optional
        Minimum homogenised conditioning index, in ``[0, 1)``; default the context's.
    characteristic_length : float, optional
        ``L`` (m) dividing the orientation columns of ``G``; default the spec's (the platform
        radius in the plugin).
    reference : sequence of float, optional
        A pose whose assembly mode every usable pose shares; default the spec's home (the
        neutral pose).
    """

    def __init__(
        self,
        model: WorkspaceContext,
        params: ParameterSet | None = None,
        lower: Sequence[float] | None = None,
        upper: Sequence[float] | None = None,
        length_limits: Sequence[tuple[float, float]] | None = None,
        margin: float | None = None,
        characteristic_length: float | None = None,
        reference: Sequence[float] | None = None,
    ):
        params = model.nominal if params is None else params
        self.length_limits = None if length_limits is None else np.array(length_limits, dtype=float)
        if self.length_limits is not None and self.length_limits.shape != (model.n_legs, 2):
            raise WorkspaceError(
                f"{model.name}: need (min, max) leg length limits (m) for {model.n_legs} legs"
            )
        self.legs = tuple(model.legs)
        length = model.spec.characteristic_length if characteristic_length is None else characteristic_length
        self.characteristic_length = float(length or 1.0)
        names = model.parameter_names
        self._gain = params.array[:, names.index("g")] if "g" in names else np.ones(model.n_legs)
        self._rho0 = params.array[:, names.index("rho0")]
        self._A = params.array[:, [names.index(n) for n in ("Ax", "Ay", "Az")]]
        self._B = params.array[:, [names.index(n) for n in ("Bx", "By", "Bz")]]
        self._limits = np.array(model.joint_limits, dtype=float)
        margin = getattr(model, "margin", 0.0) if margin is None else margin
        super().__init__(model, lower, upper, margin, params=params, reference=reference)

    # -- the predicate ---------------------------------------------------------------------------
    def _kinematics(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Leg lengths ``(N, 6)`` (m) and homogenised ``G = dq/dr`` ``(N, 6, 6)`` (dimensionless).

        A closed-form numpy kernel of the UPS leg (the framework's symbolic derivatives give the
        same ``G``; the tests check it): with ``d = p + R B - A``, ``n = d / ||d||``,
        ``dq/dp = n / g`` and ``dq/dtheta_i = w_i . ((R B) x n) / g``, where the angular velocity
        per unit rate of ``theta = (a, b, c)`` is ``w_a = R e_x``, ``w_b = Rz(c) e_y``,
        ``w_c = e_z`` for ``R = Rz(c) Ry(b) Rx(a)``.
        """
        n = poses.shape[0]
        c = poses[:, 5]
        R = rotation(poses[:, 3], poses[:, 4], c, module=np)  # (N, 3, 3)
        A, B = self._A, self._B  # (6, 3) each
        # components (N, 6) of R B (platform joints in base axes) and of d = p + R B - A
        rb = [sum(R[:, i, j, None] * B[:, j] for j in range(3)) for i in range(3)]
        d = [poses[:, i, None] + rb[i] - A[:, i] for i in range(3)]
        lengths = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        with np.errstate(all="ignore"):
            inv = 1.0 / (lengths * self._gain)  # dq/dp = n / g = d / (g ||d||)
        u = [di * inv for di in d]
        mom = [  # (R B) x n
            rb[1] * u[2] - rb[2] * u[1],
            rb[2] * u[0] - rb[0] * u[2],
            rb[0] * u[1] - rb[1] * u[0],
        ]
        scale = 1.0 / float(self.characteristic_length or 1.0)
        G = np.empty((n, A.shape[0], 6))
        G[:, :, 0], G[:, :, 1], G[:, :, 2] = u
        # w_a = R e_x (first column of R), w_b = Rz(c) e_y = (-sin c, cos c, 0), w_c = e_z
        G[:, :, 3] = sum(R[:, i, 0, None] * mom[i] for i in range(3)) * scale
        G[:, :, 4] = (np.cos(c)[:, None] * mom[1] - np.sin(c)[:, None] * mom[0]) * scale
        G[:, :, 5] = mom[2] * scale
        return lengths, G

    def _evaluate(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Leg lengths ``(N, 6)`` (m), homogenised conditioning ``(N,)``, assembly sign ``(N,)``.

        The sign is that of ``det G`` (equal to that of ``det df/dr``, the framework's
        assembly-mode label, since ``df/dr = 2 g ||d|| G`` row by row with ``g, ||d|| > 0``).
        """
        lengths, G = self._kinematics(poses)
        G = np.nan_to_num(G, nan=0.0, posinf=0.0, neginf=0.0)
        return lengths, inverse_condition(G), np.sign(np.linalg.det(G))

    def assembly_sign(self, pose: np.ndarray) -> float:
        return float(self._evaluate(np.atleast_2d(pose))[2][0])

    def conditioning(self, poses) -> np.ndarray:
        """Homogenised conditioning index (dimensionless, in ``[0, 1]``) at N poses."""
        return self._evaluate(self._as_poses(poses))[1]

    def leg_lengths(self, poses) -> np.ndarray:
        """Leg lengths ``rho0 + g q`` (m) at N poses, shape ``(N, n_legs)``."""
        return self._kinematics(self._as_poses(poses))[0]

    def usable(self, p: np.ndarray) -> np.ndarray:
        """Mask of the usable poses among poses of the box (joint limits, conditioning, mode)."""
        lengths, G = self._kinematics(p)
        q = (lengths - self._rho0) / self._gain  # the joint readings of the closed-form inverse
        lo, hi = self._limits[:, 0], self._limits[:, 1]
        with np.errstate(invalid="ignore"):
            ok = np.all((q >= lo) & (q <= hi), axis=1) & np.isfinite(G).all(axis=(1, 2))
            if self.length_limits is not None:
                ok &= np.all((lengths >= self.length_limits[:, 0]) & (lengths <= self.length_limits[:, 1]), axis=1)
        sub = np.flatnonzero(ok)  # conditioning and mode only where the strokes allow
        if sub.size:
            Gs = G[sub]
            good = _conditioned(Gs, self.margin)
            if self._sign:
                good &= np.sign(np.linalg.det(Gs)) == self._sign
            ok[sub] = good
        return ok

    def describe(self) -> dict[str, Any]:
        """JSON-ready description: the box of :meth:`pmcal.BoxWorkspace.describe` and the leg limits.

        The leg length limits are under ``leg_length_limits`` (``{leg: [min, max]}`` in m): the
        joint limits as leg lengths ``rho0 + g q`` (and within ``length_limits`` when given).
        """
        out = super().describe()
        lengths = self._rho0[:, None] + self._gain[:, None] * self._limits
        if self.length_limits is not None:
            lengths = np.column_stack([np.maximum(lengths[:, 0], self.length_limits[:, 0]),
                                       np.minimum(lengths[:, 1], self.length_limits[:, 1])])
        out["leg_length_limits"] = {leg: [float(lo), float(hi)] for leg, (lo, hi) in zip(self.legs, lengths)}
        return out
