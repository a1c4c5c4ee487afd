"""The planar 5R symmetric parallel mechanism of Durango et al. (2010): pmcal's reference plugin.

Two legs, each a driven crank ``l`` on a base revolute joint ``A`` and a distal link ``L``;
the distal links meet at the end effector ``P = (x, y)``. Leg ``k``'s constraint is Eq. 11,

    f = (x - l cos(theta) - Ax)^2 + (y - l sin(theta) - Ay)^2 - L^2 = 0,

with the active joint model of Eq. 9, ``theta = k * q + gamma``, ``q`` the encoder reading (rad).
The parameters of each leg are ``l, L, Ax, Ay, k, gamma`` (m, m, m, m, 1, rad).

Modes, fixed through design, identification and evaluation:

* **working mode "elbows out"**: each elbow ``B`` lies on the far side of the line ``A P``
  from the symmetry axis ``x = 0`` (leg 1, on the left, bends counter-clockwise from
  ``A->P``; leg 2 clockwise);
* **assembly mode "end effector above the elbows"**: ``P`` lies to the left of ``B1 -> B2``,
  i.e. above the elbows for the nominal design.

The usable workspace is the maximal inscribed workspace (MIW, Liu et al.): the largest disc
centred on the symmetry axis in which both legs reach in these modes, no singularity occurs
and the conditioning index (inverse condition number of ``dq/dr``) stays at or above a margin
(default 0.3; 0 gives the strict singularity-free MIW).

Default data: Table 2 of the paper, nominal and "real" (disturbed) values.
"""

from __future__ import annotations

import numpy as np
import sympy

import pmcal
from pmcal import Coordinate, IKBranch, Joint, LegData, LegTemplate, MechanismSpec, NoiseModel, Parameter

__version__ = pmcal.__version__  # one version source: the pmcal distribution that ships the plugin

x, y = sympy.symbols("x y", real=True)
q = sympy.Symbol("q", real=True)
l, L, Ax, Ay, k, gamma = sympy.symbols("l L Ax Ay k gamma", real=True)

theta = k * q + gamma  # Eq. 9
constraint = (x - l * sympy.cos(theta) - Ax) ** 2 + (y - l * sympy.sin(theta) - Ay) ** 2 - L**2  # Eq. 11

# Closed-form IK, elbows out: theta = atan2(y-Ay, x-Ax) - sign(Ax) * acos((d^2 + l^2 - L^2) / (2 l d)).
_d2 = (x - Ax) ** 2 + (y - Ay) ** 2
_alpha = sympy.acos((_d2 + l**2 - L**2) / (2 * l * sympy.sqrt(_d2)))
_theta_out = sympy.atan2(y - Ay, x - Ax) - sympy.sign(Ax) * _alpha
_theta_in = sympy.atan2(y - Ay, x - Ax) + sympy.sign(Ax) * _alpha

LEG = LegTemplate(
    joint=Coordinate(q, "rad", "encoder reading psi of the crank's motor"),
    parameters=(
        Parameter(l, "m", "length of the driven crank (A to elbow B)"),
        Parameter(L, "m", "length of the distal link (elbow B to end effector P)"),
        Parameter(Ax, "m", "x of the base joint A"),
        Parameter(Ay, "m", "y of the base joint A"),
        Parameter(k, "1", "encoder gain: theta = k q + gamma"),
        Parameter(gamma, "rad", "encoder offset: theta = k q + gamma"),
    ),
    constraint=constraint,
    ik_branches=(
        IKBranch("elbows out", solution=(_theta_out - gamma) / k),
        IKBranch("elbows in", solution=(_theta_in - gamma) / k),
    ),
    chain=(Joint("A", "R", actuated=True), Joint("B", "R"), Joint("P", "R")),
)

# Table 2 of the paper (SI units). Leg 2's encoder counts the other way: k = -1, gamma = pi.
NOMINAL = {
    "1": {"l": 0.75, "L": 1.1, "Ax": -0.5, "Ay": 0.0, "k": 1.0, "gamma": 0.0},
    "2": {"l": 0.75, "L": 1.1, "Ax": 0.5, "Ay": 0.0, "k": -1.0, "gamma": float(np.pi)},
}
REAL = {
    "1": {"l": 0.7507, "L": 1.0995, "Ax": -0.4988, "Ay": 0.0028, "k": 1.004, "gamma": 0.0048},
    "2": {"l": 0.7559, "L": 1.0959, "Ax": 0.4961, "Ay": 0.0066, "k": -0.9984, "gamma": 3.1418},
}


def forward(qs: np.ndarray, phis: list[np.ndarray]) -> np.ndarray:
    """Closed-form FK, end effector above the elbows: the left intersection of B1->B2 circles."""
    B = []
    for j, ph in enumerate(phis):
        lj, _, axj, ayj, kj, gj = ph
        th = kj * qs[:, j] + gj
        B.append(np.column_stack([axj + lj * np.cos(th), ayj + lj * np.sin(th)]))
    L1, L2 = phis[0][1], phis[1][1]
    e = B[1] - B[0]
    dist = np.hypot(e[:, 0], e[:, 1])
    e = e / dist[:, None]
    a = (L1**2 - L2**2 + dist**2) / (2 * dist)
    h = np.sqrt(L1**2 - a**2)  # NaN where the circles do not meet: no assembly
    n = np.column_stack([-e[:, 1], e[:, 0]])
    return B[0] + a[:, None] * e + h[:, None] * n


def workspace(context: pmcal.WorkspaceContext) -> pmcal.DiscWorkspace:
    """The MIW for the nominal parameters: the largest usable disc centred on x = 0."""
    return pmcal.maximal_inscribed_disc(context, context.nominal, context.margin, axis_point=(0.0, 0.0), span=(0.05, 2.0))


SPEC = MechanismSpec(
    name="planar-5r",
    description=(
        "Planar 5R symmetric parallel mechanism (Durango et al. 2010, Table 2): two driven "
        "cranks on base joints A1, A2 and a distal dyad meeting at the end effector P = (x, y)."
    ),
    pose=(
        Coordinate(x, "m", "end-effector x, base frame"),
        Coordinate(y, "m", "end-effector y, base frame"),
    ),
    leg=LEG,
    legs=(
        LegData("1", NOMINAL["1"], REAL["1"]),
        LegData("2", NOMINAL["2"], REAL["2"]),
    ),
    working_mode="elbows out",
    assembly_mode="end effector above the elbows (P to the left of B1 -> B2)",
    workspace=workspace,
    forward=forward,
    home=(0.0, 1.2),
    default_margin=0.3,
    noise=NoiseModel(pose=1e-4, joint=1e-4),
    spatial=False,
    idle_freedoms=1,
    extras={"reference": "Durango et al. 2010, Eq. 9, Eq. 11, Table 2"},
)


@pmcal.hookimpl
def pmcal_mechanisms() -> list[MechanismSpec]:
    """The planar 5R."""
    return [SPEC]
