"""The platform's rotation matrix, shared by the sympy leg model and the numpy workspace kernel."""

from __future__ import annotations

import numpy as np
import sympy

__all__ = ["rotation"]


def rotation(a, b, c, module=sympy):
    """``R = Rz(c) Ry(b) Rx(a)``: roll ``a``, pitch ``b``, yaw ``c`` (rad) about fixed axes.

    Parameters
    ----------
    a, b, c : sympy.Expr or array_like
        Roll, pitch and yaw (rad).
    module : module, optional
        ``sympy`` (default) for a 3 x 3 ``sympy.Matrix``, or ``numpy`` for an array of shape
        ``(..., 3, 3)``.
    """
    ca, sa = module.cos(a), module.sin(a)
    cb, sb = module.cos(b), module.sin(b)
    cc, sc = module.cos(c), module.sin(c)
    rows = [
        [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
        [-sb, cb * sa, cb * ca],
    ]
    if module is sympy:
        return sympy.Matrix(rows)
    return np.stack([np.stack(np.broadcast_arrays(*row), axis=-1) for row in rows], axis=-2)
