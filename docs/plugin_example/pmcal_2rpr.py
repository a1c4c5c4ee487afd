"""A planar 2-RPR point mechanism: a pmcal plugin written from scratch (the plugin guide's example).

Two telescopic legs join base pivots ``A_k`` to the end-effector point ``P = (x, y)``. Leg ``k``
reads its extension ``q`` (m); its length is ``rho0 + q``. Parameters per leg: ``Ax, Ay, rho0`` (m).
Working mode: the leg length is positive. Assembly mode: ``P`` above the base line ``A1 A2``.
"""

import numpy as np
import sympy

import pmcal
from pmcal import Coordinate, LegData, MechanismSpec, NoiseModel
from pmcal.legs import distance_leg

x, y = sympy.symbols("x y", real=True)
POSE = (Coordinate(x, "m", "end-effector x, base frame"), Coordinate(y, "m", "end-effector y, base frame"))
LEG = distance_leg(POSE, chain="RPR", branch="positive length")  # (x - Ax)^2 + (y - Ay)^2 - (rho0 + q)^2


def forward(qs, phis):
    """Closed-form FK: the intersection of the two leg circles to the left of A1 -> A2."""
    (a1x, a1y, r1), (a2x, a2y, r2) = phis
    rho1, rho2 = r1 + qs[:, 0], r2 + qs[:, 1]
    e = np.array([a2x - a1x, a2y - a1y])
    dist = np.hypot(*e)
    e = e / dist
    a = (rho1**2 - rho2**2 + dist**2) / (2 * dist)
    h = np.sqrt(rho1**2 - a**2)  # NaN where the legs cannot meet
    return np.array([a1x, a1y]) + a[:, None] * e + h[:, None] * np.array([-e[1], e[0]])


def workspace(context):
    """The maximal inscribed disc centred on the symmetry axis x = 0, above the base."""
    return pmcal.maximal_inscribed_disc(context, context.nominal, context.margin, axis_point=(0.0, 0.0), span=(0.1, 1.5))


SPEC = MechanismSpec(
    name="planar-2rpr", pose=POSE, leg=LEG, workspace=workspace, forward=forward,
    description="Planar 2-RPR point mechanism: two telescopic legs from base pivots A1, A2 to P = (x, y).",
    legs=(
        LegData("1", {"Ax": -0.4, "Ay": 0.0, "rho0": 0.6}, {"Ax": -0.4013, "Ay": 0.0021, "rho0": 0.6008}),
        LegData("2", {"Ax": 0.4, "Ay": 0.0, "rho0": 0.6}, {"Ax": 0.3991, "Ay": -0.0012, "rho0": 0.5985}),
    ),
    working_mode="positive length", assembly_mode="P above the base line (to the left of A1 -> A2)",
    home=(0.0, 0.6), default_margin=0.3, noise=NoiseModel(pose=1e-5, joint=1e-5), idle_freedoms=1,
)


@pmcal.hookimpl
def pmcal_mechanisms():
    """The planar 2-RPR."""
    return [SPEC]
