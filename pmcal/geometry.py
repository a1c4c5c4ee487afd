"""Rotation matrices for plugin authors, as sympy matrices (leg models) or numpy arrays (fast kernels).

Convention
----------
Rotations are active and right-handed, angles in radians. A point ``u`` given in the platform
frame is at ``p + R u`` in the base frame.

* :func:`rotation_x`, :func:`rotation_y`, :func:`rotation_z`: the elementary rotations
  ``Rx(t)``, ``Ry(t)``, ``Rz(t)`` about the base axes;
* :func:`rotation_rpy` ``(a, b, c) = Rz(c) Ry(b) Rx(a)``: roll ``a`` about the fixed base x
  axis, then pitch ``b`` about the fixed y axis, then yaw ``c`` about the fixed z axis (the same
  matrix as the intrinsic z-y'-x'' sequence yaw, pitch, roll); singular at ``b = +-pi/2``;
* :func:`rotation_2d` ``(t)``: the planar rotation by ``t``, ``[[cos t, -sin t], [sin t, cos t]]``.

:func:`inverse_condition` is the conditioning index of a stack of Jacobians (numpy), as the
framework computes it for :meth:`pmcal.KinematicModel.conditioning`.

Every function takes ``module=sympy`` (the default: a ``sympy.Matrix`` of expressions, for a
:class:`pmcal.LegTemplate` constraint) or ``module=numpy`` (arrays broadcast together, result of
shape ``(..., 3, 3)`` or ``(..., 2, 2)``, for a vectorised workspace kernel), so the two never
disagree::

    from pmcal.geometry import rotation_rpy

    R = rotation_rpy(a, b, c)                       # sympy symbols -> 3 x 3 sympy.Matrix
    Rn = rotation_rpy(poses[:, 3], poses[:, 4], poses[:, 5], module=numpy)   # (N, 3, 3)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy

__all__ = ["rotation_x", "rotation_y", "rotation_z", "rotation_rpy", "rotation_2d", "inverse_condition"]


def _matrix(rows: list[list[Any]], module) -> Any:
    if module is sympy:
        return sympy.Matrix(rows)
    return np.stack([np.stack(np.broadcast_arrays(*row), axis=-1) for row in rows], axis=-2)


def _cs(t, module) -> tuple[Any, Any, Any, Any]:
    one = 1 if module is sympy else np.ones_like(np.asarray(t, dtype=float))
    return module.cos(t), module.sin(t), one, 0 * one


def rotation_x(t, module=sympy):
    """``Rx(t)``: rotation by ``t`` (rad) about the x axis.

    Parameters
    ----------
    t : sympy.Expr or array_like
    module : module, optional
        ``sympy`` (default) or ``numpy``.

    Returns
    -------
    sympy.Matrix or ndarray
        The 3 x 3 rotation matrix (with numpy, an array of shape ``(..., 3, 3)``).
    """
    c, s, one, zero = _cs(t, module)
    return _matrix([[one, zero, zero], [zero, c, -s], [zero, s, c]], module)


def rotation_y(t, module=sympy):
    """``Ry(t)``: rotation by ``t`` (rad) about the y axis (parameters as :func:`rotation_x`).

    Returns
    -------
    sympy.Matrix or ndarray
        The 3 x 3 rotation matrix (with numpy, an array of shape ``(..., 3, 3)``).
    """
    c, s, one, zero = _cs(t, module)
    return _matrix([[c, zero, s], [zero, one, zero], [-s, zero, c]], module)


def rotation_z(t, module=sympy):
    """``Rz(t)``: rotation by ``t`` (rad) about the z axis (parameters as :func:`rotation_x`).

    Returns
    -------
    sympy.Matrix or ndarray
        The 3 x 3 rotation matrix (with numpy, an array of shape ``(..., 3, 3)``).
    """
    c, s, one, zero = _cs(t, module)
    return _matrix([[c, -s, zero], [s, c, zero], [zero, zero, one]], module)


def rotation_rpy(a, b, c, module=sympy):
    """``R = Rz(c) Ry(b) Rx(a)``: roll ``a``, pitch ``b``, yaw ``c`` (rad) about the fixed base axes.

    Parameters
    ----------
    a, b, c : sympy.Expr or array_like
        Roll, pitch and yaw (rad).
    module : module, optional
        ``sympy`` (default) for a 3 x 3 ``sympy.Matrix``, or ``numpy`` for an array of shape
        ``(..., 3, 3)``.

    Returns
    -------
    sympy.Matrix or ndarray
        The rotation matrix taking platform-frame vectors to the base frame.
    """
    ca, sa = module.cos(a), module.sin(a)
    cb, sb = module.cos(b), module.sin(b)
    cc, sc = module.cos(c), module.sin(c)
    rows = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ]
    return _matrix(rows, module)


def rotation_2d(t, module=sympy):
    """The planar rotation by ``t`` (rad): ``[[cos t, -sin t], [sin t, cos t]]``.

    Parameters
    ----------
    t : sympy.Expr or array_like
    module : module, optional
        ``sympy`` (default) for a 2 x 2 ``sympy.Matrix``, or ``numpy`` for ``(..., 2, 2)``.

    Returns
    -------
    sympy.Matrix or ndarray
        The 2 x 2 rotation matrix.
    """
    c, s = module.cos(t), module.sin(t)
    return _matrix([[c, -s], [s, c]], module)


def inverse_condition(A: np.ndarray) -> np.ndarray:
    """``s_min / s_max`` of each matrix of a stack ``(N, a, b)``: 1 for a perfectly conditioned one, 0 at a singularity.

    In closed form for 2 x 2 matrices, by SVD otherwise. A matrix with a non-finite entry (a
    singular pose's) gets 0.

    Parameters
    ----------
    A : numpy.ndarray, shape (N, a, b)

    Returns
    -------
    numpy.ndarray, shape (N,)
    """
    A = np.asarray(A, float)
    if A.shape[1:] == (2, 2):
        a, b, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
        fro = a * a + b * b + c * c + d * d
        det = np.abs(a * d - b * c)
        disc = np.sqrt(np.maximum(fro * fro - 4.0 * det * det, 0.0))
        smax2 = 0.5 * (fro + disc)
        with np.errstate(all="ignore"):
            return np.where(smax2 > 0, det / smax2, 0.0)
    out = np.zeros(A.shape[0])
    finite = np.isfinite(A).all(axis=(1, 2))  # LAPACK refuses inf/NaN entries (numpy >= 2.5)
    if finite.any():
        s = np.linalg.svd(A[finite], compute_uv=False)
        with np.errstate(all="ignore"):
            out[finite] = np.where(s[:, 0] > 0, s[:, -1] / s[:, 0], 0.0)
    return out
