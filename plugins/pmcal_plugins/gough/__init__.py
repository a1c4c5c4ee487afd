"""The 6-UPS Gough-Stewart platform: pmcal's second reference plugin (a spatial mechanism).

Six identical legs join the base to the moving platform. Leg ``k`` has a universal joint
``A_k`` on the base, an actuated prismatic joint (the leg's length is measured) and a spherical
joint ``B_k`` on the platform.

Pose and orientation convention
-------------------------------
The pose is ``r = (x, y, z, a, b, c)``: ``p = (x, y, z)`` (m) is the origin of the platform
frame in the base frame, and ``(a, b, c)`` (rad) are roll-pitch-yaw angles about the *fixed*
base axes,

    R(a, b, c) = Rz(c) Ry(b) Rx(a),

so that a point ``u`` of the platform frame is at ``p + R u`` in the base frame. The
parametrisation is singular at ``b = +-pi/2``, far outside the workspace (``|b| <= 0.25 rad``).
The measured pose is these six numbers for the platform frame, e.g. from a laser tracker's
6-DOF probe fixed to the platform and registered to the platform frame.

Leg model
---------
With ``d = p + R(a, b, c) B - A`` (m), leg ``k``'s constraint is the squared closure equation

    f = ||d||^2 - (rho0 + q)^2 = 0,

(no square root), where the joint reading ``q`` (m) is the extension read by the leg's linear
encoder and ``rho0`` (m) the leg length at ``q = 0``: leg length ``= rho0 + q``. The seven
parameters per leg are ``Ax, Ay, Az`` (base joint, base frame, m), ``Bx, By, Bz`` (platform
joint, platform frame, m) and ``rho0`` (m). :func:`make_spec` with ``gain=True`` adds an
encoder gain ``g`` (1, nominal 1): leg length ``= rho0 + g q``. The closed-form inverse is
``q = (||d|| - rho0) / g`` (branch ``"extended"``, the only one with a positive leg length).
There is no closed-form forward kinematics: the framework runs Newton on the six stacked
constraints from :data:`HOME`, the neutral pose (assembly mode: platform above the base,
the one connected to the neutral pose).

Nominal geometry (SI units)
---------------------------
* base joints on a circle of radius ``R_BASE = 0.5`` m in the plane ``z = 0``, in pairs centred
  at 0, 120, 240 deg, the two joints of a pair at +-15 deg from the pair's centre;
* platform joints on a circle of radius ``R_PLATFORM = 0.3`` m in the platform plane
  (platform ``z = 0``), in pairs centred at 60, 180, 300 deg, +-15 deg;
* leg ``k`` (k = 1..6) joins the base joint at ``BASE_ANGLES_DEG[k-1]`` to the nearest
  platform joint of the neighbouring pair, ``PLATFORM_ANGLES_DEG[k-1]``, so no two legs cross
  (each leg turns by 30 deg about z, alternately clockwise and counter-clockwise);
* neutral pose :data:`HOME` ``= (0, 0, Z0, 0, 0, 0)`` with ``Z0 = 0.6`` m; there every leg has
  the same length ``L0`` (about 0.664 m) and ``rho0 = L0`` so that ``q = 0`` at the neutral pose;
* leg length limits ``[L0 - STROKE/2, L0 + STROKE/2]`` with a stroke ``STROKE = 0.3`` m,
  stored in ``extras["leg_length_limits"]``.

Default "real" parameters: the nominal ones plus :data:`DISTURBANCES`, one fixed draw of a
normal distribution of standard deviation 1 mm on every joint coordinate and on ``rho0``
(``numpy.random.default_rng(20250613).normal(0, 1e-3, (6, 7))``, rounded to 1 um and written
out literally so it never changes); with the gain, ``g`` is 1 plus :data:`GAIN_DISTURBANCES`
(a draw of standard deviation 5e-4 from the same generator).

Measurement noise (the defaults of :attr:`SPEC.noise`)
------------------------------------------------------
* position: 1e-5 m (10 um, a laser tracker at about 1 m);
* orientation: 1e-4 rad (about 0.006 deg, a tracker's 6-DOF probe);
* leg-length reading: 1e-6 m (1 um, an incremental linear encoder).

Usable workspace
----------------
:class:`~pmcal_plugins.gough.GoughWorkspace`: the box ``|x|, |y| <= 0.1`` m,
``|z - Z0| <= 0.08`` m, ``|a|, |b|, |c| <= 0.25`` rad, restricted to poses with every leg
length within its limits, the homogenised conditioning index (orientation columns of ``dq/dr``
divided by ``R_PLATFORM``) at least the margin, and the assembly mode of the neutral pose.
Over the box the homogenised index lies between 0.204 and 0.322 (0.286 at the neutral pose;
the framework's unhomogenised :meth:`~pmcal.KinematicModel.conditioning`, which mixes m and
rad, gives 0.10 to 0.14 and 0.125). The default margin :data:`DEFAULT_MARGIN` = 0.22 leaves
92.1 % of the box usable (the strokes remove 7.6 %, the margin 0.3 %); a margin of 0.25 leaves
61 %. Filtering 100,000 candidate poses takes about 0.25 s (numpy kernel, Cholesky-certified
margin test) and the identification Jacobians of the six legs on the ~92,000 usable ones
another 0.18 s.
"""

from __future__ import annotations

import numpy as np
import sympy

import pmcal
from pmcal import (
    Coordinate,
    IKBranch,
    Joint,
    LegData,
    LegTemplate,
    MechanismSpec,
    NoiseModel,
    Parameter,
)

from ._linuxcnc import LinuxCNCExporter
from ._rotation import rotation
from ._workspace import GoughWorkspace

__version__ = pmcal.__version__  # one version source: the pmcal distribution that ships the plugin

__all__ = [
    "SPEC",
    "make_spec",
    "GoughWorkspace",
    "LinuxCNCExporter",
    "rotation",
    "workspace",
    "HOME",
    "R_BASE",
    "R_PLATFORM",
    "Z0",
    "STROKE",
    "DEFAULT_MARGIN",
    "L0",
    "LENGTH_LIMITS",
    "BOX_LOWER",
    "BOX_UPPER",
    "NOISE",
    "NOMINAL_GEOMETRY",
    "DISTURBANCES",
    "GAIN_DISTURBANCES",
]

# -- geometry (m, deg) --------------------------------------------------------------------------
R_BASE = 0.5  #: radius of the base joint circle (m)
R_PLATFORM = 0.3  #: radius of the platform joint circle (m)
Z0 = 0.6  #: height of the platform frame above the base frame at the neutral pose (m)
STROKE = 0.3  #: total leg length stroke (m), centred on the neutral length
HALF_PAIR_DEG = 15.0  #: half the angle between the two joints of a pair (deg)
BASE_PAIRS_DEG = (0.0, 120.0, 240.0)  #: centres of the base joint pairs (deg)
#: Angles (deg) of the base joints of legs 1..6: each pair's centre -15, +15.
BASE_ANGLES_DEG = tuple(t + s * HALF_PAIR_DEG for t in BASE_PAIRS_DEG for s in (-1.0, 1.0))
#: Angles (deg) of the platform joints of legs 1..6: leg 2j+1 (2j+2) goes to the nearest joint of
#: the platform pair centred 60 deg before (after) its base pair, at -45 (+45) deg from the base
#: pair's centre; the platform pairs are centred at 60, 180, 300 deg.
PLATFORM_ANGLES_DEG = tuple(
    t + s * (60.0 - HALF_PAIR_DEG) for t in BASE_PAIRS_DEG for s in (-1.0, 1.0)
)
#: Leg length at the neutral pose (m), the same for every leg: sqrt(R_BASE^2 + R_PLATFORM^2 -
#: 2 R_BASE R_PLATFORM cos 30 deg + Z0^2), about 0.6635 m.
L0 = float(
    np.sqrt(R_BASE**2 + R_PLATFORM**2 - 2 * R_BASE * R_PLATFORM * np.cos(np.deg2rad(30.0)) + Z0**2)
)
HOME = (0.0, 0.0, Z0, 0.0, 0.0, 0.0)  #: neutral pose (m, m, m, rad, rad, rad)

#: Box of the usable workspace, lower bounds of (x, y, z, a, b, c) in (m, m, m, rad, rad, rad).
BOX_LOWER = (-0.1, -0.1, Z0 - 0.08, -0.25, -0.25, -0.25)
#: Box of the usable workspace, upper bounds of (x, y, z, a, b, c) in (m, m, m, rad, rad, rad).
BOX_UPPER = (0.1, 0.1, Z0 + 0.08, 0.25, 0.25, 0.25)
#: Default margin on the homogenised conditioning index (dimensionless). Over the box the index
#: lies between 0.204 and 0.322 (0.286 at the neutral pose): 0.22 removes the worst 0.3 % of the
#: box, the strokes another 7.6 %; 92 % of the box is usable.
DEFAULT_MARGIN = 0.22

# -- symbols ------------------------------------------------------------------------------------
x, y, z, a, b, c = sympy.symbols("x y z a b c", real=True)
q = sympy.Symbol("q", real=True)
Ax, Ay, Az, Bx, By, Bz, rho0, g = sympy.symbols("Ax Ay Az Bx By Bz rho0 g", real=True)

_p = sympy.Matrix([x, y, z])
_d = _p + rotation(a, b, c) * sympy.Matrix([Bx, By, Bz]) - sympy.Matrix([Ax, Ay, Az])
_d2 = _d.dot(_d)  # squared leg length ||p + R B - A||^2 (m^2)

_POSE = (
    Coordinate(x, "m", "platform position x, base frame"),
    Coordinate(y, "m", "platform position y, base frame"),
    Coordinate(z, "m", "platform position z, base frame (up)"),
    Coordinate(a, "rad", "roll: R = Rz(c) Ry(b) Rx(a), about the fixed base x axis"),
    Coordinate(b, "rad", "pitch: about the fixed base y axis"),
    Coordinate(c, "rad", "yaw: about the fixed base z axis"),
)

_PARAMETERS = (
    Parameter(Ax, "m", "x of the base universal joint A, base frame"),
    Parameter(Ay, "m", "y of the base universal joint A, base frame"),
    Parameter(Az, "m", "z of the base universal joint A, base frame"),
    Parameter(Bx, "m", "x of the platform spherical joint B, platform frame"),
    Parameter(By, "m", "y of the platform spherical joint B, platform frame"),
    Parameter(Bz, "m", "z of the platform spherical joint B, platform frame"),
    Parameter(rho0, "m", "leg length A-B at zero encoder reading: length = rho0 + q"),
)
_NAMES = tuple(p.name for p in _PARAMETERS)

_CHAIN = (Joint("A", "U"), Joint("P", "P", actuated=True), Joint("B", "S"))


def _on_circle(radius: float, angle_deg: float) -> tuple[float, float, float]:
    t = np.deg2rad(angle_deg)
    return (float(radius * np.cos(t)), float(radius * np.sin(t)), 0.0)


#: Nominal parameters of legs "1".."6" without gain: Ax, Ay, Az, Bx, By, Bz, rho0 (m).
NOMINAL_GEOMETRY: dict[str, dict[str, float]] = {
    str(k + 1): dict(
        zip(_NAMES, (*_on_circle(R_BASE, tb), *_on_circle(R_PLATFORM, tp), L0), strict=True)
    )
    for k, (tb, tp) in enumerate(zip(BASE_ANGLES_DEG, PLATFORM_ANGLES_DEG, strict=True))
}

#: Disturbances (m) of Ax, Ay, Az, Bx, By, Bz, rho0 of legs 1..6 in the default real mechanism:
#: ``numpy.random.default_rng(20250613).normal(0, 1e-3, (6, 7))`` rounded to 1e-6 m.
DISTURBANCES = (
    (-0.000621, +0.002104, +0.000177, -0.001475, -0.000794, +0.000093, +0.000288),
    (+0.000102, +0.000903, +0.001270, -0.001080, +0.000246, +0.001264, +0.000657),
    (-0.001006, -0.000237, -0.000749, +0.000471, +0.000195, +0.001218, +0.000945),
    (+0.000129, +0.003299, +0.000121, +0.002520, -0.001000, -0.000525, +0.001209),
    (-0.000323, +0.000748, +0.001006, -0.000029, -0.000434, +0.000349, -0.001222),
    (+0.001427, -0.000810, -0.000467, +0.001962, -0.000021, +0.000463, -0.000038),
)
#: Disturbances (1) of the gain g of legs 1..6 in the default real mechanism (``gain=True``):
#: the next draw of the same generator, ``normal(0, 5e-4, 6)``, rounded to 1e-6.
GAIN_DISTURBANCES = (+0.000815, -0.000124, -0.000611, -0.000015, +0.000383, -0.000505)

#: Leg length limits (m) of every leg: the neutral length +- half the stroke.
LENGTH_LIMITS = (L0 - STROKE / 2, L0 + STROKE / 2)

#: Default measurement noise (standard deviations, SI): position 1e-5 m (laser tracker),
#: orientation 1e-4 rad (6-DOF probe), leg-length reading 1e-6 m (linear encoder).
NOISE = NoiseModel(pose=(1e-5, 1e-5, 1e-5, 1e-4, 1e-4, 1e-4), joint=1e-6)


def workspace(context: pmcal.WorkspaceContext) -> GoughWorkspace:
    """The usable workspace for the nominal parameters: the pose box filtered (module docstring).

    Parameters
    ----------
    context : pmcal.WorkspaceContext
        Of a spec built by :func:`make_spec`; ``context.margin`` is the minimum homogenised
        conditioning index (dimensionless).
    """
    extras = context.spec.extras
    limits = extras["leg_length_limits"]
    return GoughWorkspace(
        context,
        context.nominal,
        extras["box_lower"],
        extras["box_upper"],
        [limits[leg] for leg in context.legs],
        context.margin,
        characteristic_length=extras["characteristic_length"],
        reference=HOME,
    )


def make_spec(gain: bool = False) -> MechanismSpec:
    """Build the Gough-Stewart specification.

    Parameters
    ----------
    gain : bool, optional
        Add an encoder gain ``g`` (dimensionless, nominal 1) to every leg: leg length
        ``rho0 + g q``. The spec is then named ``"gough-gain"`` (not registered by default).

    Returns
    -------
    MechanismSpec
        A new specification (its model is built and cached by :func:`pmcal.build_model`).
    """
    length = rho0 + g * q if gain else rho0 + q
    solution = (sympy.sqrt(_d2) - rho0) / g if gain else sympy.sqrt(_d2) - rho0
    parameters: tuple[Parameter, ...] = _PARAMETERS
    if gain:
        parameters += (Parameter(g, "1", "encoder gain: leg length = rho0 + g q"),)
    leg = LegTemplate(
        joint=Coordinate(q, "m", "leg extension read by the linear encoder: leg length = rho0 + q"),
        parameters=parameters,
        constraint=_d2 - length**2,
        ik_branches=(IKBranch("extended", solution=solution),),
        chain=_CHAIN,
    )
    legs = []
    for k, (name, nominal) in enumerate(NOMINAL_GEOMETRY.items()):
        nom = dict(nominal)
        real = {p: nom[p] + DISTURBANCES[k][i] for i, p in enumerate(_NAMES)}  # m
        if gain:
            nom["g"] = 1.0
            real["g"] = 1.0 + GAIN_DISTURBANCES[k]
        legs.append(LegData(name, nom, real))
    return MechanismSpec(
        name="gough-gain" if gain else "gough",
        description=(
            "6-UPS Gough-Stewart platform: base universal joints on a 0.5 m circle, platform "
            "spherical joints on a 0.3 m circle, in pairs 30 deg apart; measured leg lengths; "
            "pose (x, y, z, a, b, c) with R = Rz(c) Ry(b) Rx(a)"
            + ("; with an encoder gain per leg." if gain else ".")
        ),
        pose=_POSE,
        leg=leg,
        legs=tuple(legs),
        working_mode="extended",
        assembly_mode=(
            "platform above the base: the assembly connected to the neutral pose "
            "(x, y, z, a, b, c) = (0, 0, 0.6 m, 0, 0, 0)"
        ),
        workspace=workspace,
        forward=None,
        home=HOME,
        default_margin=DEFAULT_MARGIN,
        noise=NOISE,
        spatial=True,
        idle_freedoms=0,
        characteristic_length=R_PLATFORM,
        orientation_convention="xyz",  # R = Rz(c) Ry(b) Rx(a): extrinsic rotations about x, y, z
        extras={
            "orientation": (
                "R = Rz(c) Ry(b) Rx(a): roll a, pitch b, yaw c (rad) about the fixed base axes; "
                "singular at b = +-pi/2"
            ),
            "measurement": "position and the three angles of the platform frame (6-DOF probe)",
            "base_radius": R_BASE,
            "platform_radius": R_PLATFORM,
            "neutral_height": Z0,
            "neutral_leg_length": L0,
            "base_joint_angles_deg": list(BASE_ANGLES_DEG),
            "platform_joint_angles_deg": list(PLATFORM_ANGLES_DEG),
            "stroke": STROKE,
            "leg_length_limits": {name: list(LENGTH_LIMITS) for name in NOMINAL_GEOMETRY},
            "box_lower": list(BOX_LOWER),
            "box_upper": list(BOX_UPPER),
            "characteristic_length": R_PLATFORM,
            "noise": "position 1e-5 m (laser tracker), orientation 1e-4 rad (6-DOF probe), "
            "leg length 1e-6 m (linear encoder)",
            "real_parameters": "nominal + fixed draws of sigma 1 mm (pmcal_plugins.gough.DISTURBANCES)"
            + (" and sigma 5e-4 on g (GAIN_DISTURBANCES)" if gain else ""),
        },
    )


SPEC = make_spec()
#: The ``linuxcnc`` exporter (one instance, so registering it twice is no conflict).
LINUXCNC = LinuxCNCExporter()


@pmcal.hookimpl
def pmcal_mechanisms() -> list[MechanismSpec]:
    """The Gough-Stewart platform (without encoder gains)."""
    return [SPEC]


@pmcal.hookimpl
def pmcal_exporters() -> list[pmcal.Exporter]:
    """The ``linuxcnc`` export format (LinuxCNC genhexkins HAL settings)."""
    return [LINUXCNC]
