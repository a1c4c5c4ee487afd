"""Turning a leg template's sympy expressions into vectorized numpy functions (once, cached)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sympy

from ._types import MechanismSpec


@dataclass(frozen=True)
class CompiledLeg:
    """Lambdified functions of one leg template.

    Every function takes ``(*r, q, *phi)`` as arrays broadcastable to ``(N,)``.

    Attributes
    ----------
    f : callable
        The constraint ``f(r, q, phi)``.
    derivatives : callable
        Returns the list ``[f, df/dq, df/dphi_1..n, df/dr_1..m]`` (common subexpressions shared).
    jacobian_c : callable
        Returns the list ``[dq/dphi_1..n]``: the identification Jacobian
        ``C = -(df/dq)^-1 df/dphi`` (implicit function theorem), compiled as such.
    jacobians : callable
        Returns the list ``[dq/dphi_1..n, dq/dr_1..m]``: ``C`` and the pose Jacobian
        ``G = -(df/dq)^-1 df/dr``.
    ik : dict of str to callable
        Closed-form IK per branch name, ``(*r, *phi) -> q``.
    seeds : dict of str to callable
        Newton seeds per branch name, ``(*r, *phi) -> q``.
    expressions : dict of str to sympy.Expr
        The sympy expressions behind ``derivatives``, for the compliance kit.
    """

    f: Callable
    derivatives: Callable
    jacobian_c: Callable
    jacobians: Callable
    ik: dict
    seeds: dict
    expressions: dict


def compile_leg(spec: MechanismSpec) -> CompiledLeg:
    """Derive and lambdify everything the framework needs from a leg template.

    Parameters
    ----------
    spec : MechanismSpec
        The mechanism; its ``leg`` template is compiled.

    Returns
    -------
    CompiledLeg
    """
    leg = spec.leg
    r = [c.symbol for c in spec.pose]
    q = leg.joint.symbol
    phi = [p.symbol for p in leg.parameters]
    f = sympy.sympify(leg.constraint)
    exprs = {"f": f, "f_q": sympy.diff(f, q)}
    for p in phi:
        exprs[f"f_{p.name}"] = sympy.diff(f, p)
    for c in r:
        exprs[f"f_{c.name}"] = sympy.diff(f, c)
    args = [*r, q, *phi]
    f_fn = sympy.lambdify(args, f, modules="numpy", cse=True)
    d_fn = sympy.lambdify(args, [sympy.factor_terms(e) for e in exprs.values()], modules="numpy", cse=True)
    # dq/dx = -f_x / f_q, compiled as such: cse computes the reciprocal of f_q once, and pulling
    # common factors out of sums first (factor_terms) saves array operations (30-40 % faster)
    c_exprs = [sympy.factor_terms(-exprs[f"f_{p.name}"] / exprs["f_q"]) for p in phi]
    g_exprs = [sympy.factor_terms(-exprs[f"f_{c.name}"] / exprs["f_q"]) for c in r]
    c_fn = sympy.lambdify(args, c_exprs, modules="numpy", cse=True)
    cg_fn = sympy.lambdify(args, c_exprs + g_exprs, modules="numpy", cse=True)
    ik: dict[str, Callable] = {}
    seeds: dict[str, Callable] = {}
    for branch in leg.ik_branches:
        if branch.solution is not None:
            ik[branch.name] = sympy.lambdify([*r, *phi], sympy.sympify(branch.solution), modules="numpy", cse=True)
        if branch.seed is not None:
            seeds[branch.name] = sympy.lambdify([*r, *phi], sympy.sympify(branch.seed), modules="numpy")
    return CompiledLeg(f_fn, d_fn, c_fn, cg_fn, ik, seeds, exprs)



def stack_columns(values, shape: tuple[int, ...]) -> np.ndarray:
    """Stack lambdified outputs (arrays or scalars broadcastable to ``shape``) along a last axis."""
    out = np.empty((*shape, len(values)))
    for j, v in enumerate(values):
        out[..., j] = v
    return out


def broadcast_columns(values, n: int) -> np.ndarray:
    """Stack lambdified outputs (arrays or scalars) into an ``(n, len(values))`` float array."""
    return stack_columns(values, (n,))
