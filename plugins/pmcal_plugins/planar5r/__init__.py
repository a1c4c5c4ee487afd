"""The planar 5R symmetric parallel mechanism of Durango et al. (2010): pmcal's reference plugin.

Two legs, each a driven crank ``l`` on a base revolute joint ``A`` and a distal link ``L``;
the distal links meet at the end effector ``P = (x, y)``. Leg ``k``'s constraint is Eq. 11,

    f = (x - l cos(theta) - Ax)^2 + (y - l sin(theta) - Ay)^2 - L^2 = 0,

with the active joint model of Eq. 9, ``theta = k * q + gamma``, ``q`` the encoder reading (rad).
The parameters of each leg are ``l, L, Ax, Ay, k, gamma`` (m, m, m, m, 1, rad).

Modes, fixed through design, identification and evaluation:

* **working mode "elbows out"**: each elbow ``B`` lies on the far side of the line ``A P``
  from the symmetry axis (leg 1, on the left, bends counter-clockwise from ``A->P``; leg 2
  clockwise). Each leg states its branch (``LegData.modes``), so the mode does not depend on
  where the base frame is: with the frame at ``A1`` (``Ax = 0``) the inverse kinematics is the
  same;
* **assembly mode "end effector above the elbows"**: ``P`` lies to the left of ``B1 -> B2``,
  i.e. above the elbows for the nominal design.

The usable workspace is the maximal inscribed workspace (MIW, Liu et al.): the largest disc
centred on the symmetry axis in which both legs reach in these modes, no singularity occurs
and the conditioning index (inverse condition number of ``dq/dr``) stays at or above a margin
(default 0.3; 0 gives the strict singularity-free MIW).

Default data: Table 2 of the paper, nominal and "real" (disturbed) values.

Family: :attr:`SPEC.family <pmcal.MechanismSpec.family>` builds the symmetric 5R of any size
from ``crank`` (l), ``link`` (L) and ``half_distance`` (the base joints at ``x = -+d``), all in
m (:func:`make_spec`); a member of another size carries the paper's manufacturing errors (Table 2
real minus nominal) as its real values. The workspace is searched along the axis up to 1.08
times the reach ``l + L``.
"""

from __future__ import annotations

import numpy as np
import sympy

import pmcal
from pmcal import Coordinate, FamilyParameter, LegData, MechanismFamily, MechanismSpec, NoiseModel
from pmcal.legs import rr_dyad

__version__ = pmcal.__version__  # one version source: the pmcal distribution that ships the plugin

x, y = sympy.symbols("x y", real=True)
q = sympy.Symbol("q", real=True)
l, L, Ax, Ay, k, gamma = sympy.symbols("l L Ax Ay k gamma", real=True)
POSE = (Coordinate(x, "m", "end-effector x, base frame"), Coordinate(y, "m", "end-effector y, base frame"))

#: The leg, Eq. 9 and Eq. 11; IK closed form, elbows out: theta = atan2(y-Ay, x-Ax) +- acos((d^2 + l^2 - L^2) / (2 l d)),
#: + (counter-clockwise) for leg 1, - (clockwise) for leg 2 (each leg's ``modes``).
LEG = rr_dyad(POSE)
theta = k * q + gamma  # Eq. 9
constraint = LEG.constraint  # Eq. 11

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
    """Closed-form FK, end effector above the elbows: the left intersection of the B1->B2 circles."""
    (l1, L1, ax1, ay1, k1, g1), (l2, L2, ax2, ay2, k2, g2) = phis
    t1, t2 = k1 * qs[:, 0] + g1, k2 * qs[:, 1] + g2
    b1x, b1y = ax1 + l1 * np.cos(t1), ay1 + l1 * np.sin(t1)  # elbow B1
    ex, ey = ax2 + l2 * np.cos(t2) - b1x, ay2 + l2 * np.sin(t2) - b1y  # B1 -> B2
    dist = np.hypot(ex, ey)
    ex, ey = ex / dist, ey / dist
    a = (L1**2 - L2**2 + dist**2) / (2 * dist)
    h = np.sqrt(L1**2 - a**2)  # NaN where the circles do not meet: no assembly
    return np.column_stack([b1x + a * ex - h * ey, b1y + a * ey + h * ex])


def workspace(context: pmcal.WorkspaceContext) -> pmcal.DiscWorkspace:
    """The MIW for the nominal parameters: the largest usable disc centred on x = 0."""
    reach = max(d.nominal["l"] + d.nominal["L"] for d in context.spec.legs)  # of the spec, not a calibration
    span = (0.05, 2.0 * reach / 1.85)  # (0.05, 2.0) m for the paper's 5R
    return pmcal.maximal_inscribed_disc(context, context.nominal, context.margin, axis_point=(0.0, 0.0), span=span)


#: Each leg's branch of the working modes: the left leg's elbow turns counter-clockwise from A -> P when out.
_MODES = {"1": {"elbows out": "elbow counter-clockwise", "elbows in": "elbow clockwise"},
          "2": {"elbows out": "elbow clockwise", "elbows in": "elbow counter-clockwise"}}

_FAMILY = (("crank", "m", 0.75, "length l of the driven cranks"), ("link", "m", 1.1, "length L of the distal links"),
           ("half_distance", "m", 0.5, "half the distance between the base joints, at x = -d and x = d"))


def make_spec(crank: float = 0.75, link: float = 1.1, half_distance: float = 0.5) -> MechanismSpec:
    """The symmetric 5R with these lengths (m); the defaults are the paper's (Table 2)."""
    values = {"crank": float(crank), "link": float(link), "half_distance": float(half_distance)}
    legs = []
    for name, side, gain, offset in (("1", -1.0, 1.0, 0.0), ("2", 1.0, -1.0, float(np.pi))):
        nominal = {"l": values["crank"], "L": values["link"], "Ax": side * values["half_distance"], "Ay": 0.0,
                   "k": gain, "gamma": offset}
        paper = nominal == NOMINAL[name]
        real = REAL[name] if paper else {p: v + REAL[name][p] - NOMINAL[name][p] for p, v in nominal.items()}
        legs.append(LegData(name, nominal, real, modes=_MODES[name]))
    return MechanismSpec(
        name="planar-5r",
        description=(
            "Planar 5R symmetric parallel mechanism (Durango et al. 2010, Table 2): two driven "
            "cranks on base joints A1, A2 and a distal dyad meeting at the end effector P = (x, y)."
        ),
        pose=POSE,
        leg=LEG,
        legs=tuple(legs),
        working_mode="elbows out",
        assembly_mode="end effector above the elbows (P to the left of B1 -> B2)",
        workspace=workspace,
        forward=forward,
        home=(0.0, 1.2 * (values["crank"] + values["link"]) / 1.85),
        default_margin=0.3,
        noise=NoiseModel(pose=1e-4, joint=1e-4),
        spatial=False,
        idle_freedoms=1,
        extras={"reference": "Durango et al. 2010, Eq. 9, Eq. 11, Table 2"},
        # a planar sensor (a camera or a tracker) 1.6 m from the base centre, turned 20 deg; its true
        # frame (for simulation) is off by a few mm and mrad
        setup=pmcal.MeasurementSetup(sensor=pmcal.SensorFrame(pose=(1.5, -0.5, 0.349), real=(1.5032, -0.4978, 0.3517))),
        family=MechanismFamily(tuple(FamilyParameter(n, u, values[n], d) for n, u, _, d in _FAMILY), make_spec,
                               "symmetric planar 5R mechanisms: base joints at x = -+d, cranks l, distal links L"),
    )


SPEC = make_spec()


@pmcal.hookimpl
def pmcal_mechanisms() -> list[MechanismSpec]:
    """The planar 5R."""
    return [SPEC]
