"""BoxWorkspace on a mechanism with orientation (a planar 3-RPR), and the kit's workspace check."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
import sympy

import pmcal
import pmcal.testing
from pmcal import Coordinate, IKBranch, Joint, LegData, LegTemplate, MechanismSpec, NoiseModel, Parameter

x, y, phi, q = sympy.symbols("x y phi q", real=True)
Ax, Ay, bx, by, rho0 = sympy.symbols("Ax Ay bx by rho0", real=True)
BX = x + sympy.cos(phi) * bx - sympy.sin(phi) * by
BY = y + sympy.sin(phi) * bx + sympy.cos(phi) * by

LEG = LegTemplate(
    joint=Coordinate(q, "m", "extension: leg length rho0 + q"),
    parameters=(
        Parameter(Ax, "m", "base pivot x"),
        Parameter(Ay, "m", "base pivot y"),
        Parameter(bx, "m", "platform pivot x, platform frame"),
        Parameter(by, "m", "platform pivot y, platform frame"),
        Parameter(rho0, "m", "leg length at zero extension"),
    ),
    constraint=(BX - Ax) ** 2 + (BY - Ay) ** 2 - (rho0 + q) ** 2,
    ik_branches=(IKBranch("positive length", solution=sympy.sqrt((BX - Ax) ** 2 + (BY - Ay) ** 2) - rho0),),
    chain=(Joint("A", "R"), Joint("slider", "P", actuated=True), Joint("B", "R")),
)
LOWER, UPPER = (-0.1, -0.1, 0.4), (0.1, 0.1, 1.0)


def _legs():
    out = []
    rng = np.random.default_rng(5)
    for k, a in enumerate(np.deg2rad([90.0, 210.0, 330.0])):
        c, s = np.cos(a), np.sin(a)
        nominal = {"Ax": 0.5 * c, "Ay": 0.5 * s, "bx": 0.1 * c, "by": 0.1 * s, "rho0": 0.3}
        real = {n: v + float(rng.normal(0.0, 2e-3)) for n, v in nominal.items()}
        out.append(LegData(str(k + 1), nominal, real))
    return tuple(out)


def box_workspace(context):
    return pmcal.BoxWorkspace(context, LOWER, UPPER, context.margin)


SPEC = MechanismSpec(
    name="test-3rpr",
    description="planar 3-RPR (tests)",
    pose=(Coordinate(x, "m", "x"), Coordinate(y, "m", "y"), Coordinate(phi, "rad", "platform angle")),
    leg=LEG,
    legs=_legs(),
    working_mode="positive length",
    assembly_mode="that of home",
    workspace=box_workspace,
    home=(0.0, 0.0, 0.7),
    default_margin=0.3,
    noise=NoiseModel(pose=(1e-5, 1e-5, 1e-4), joint=1e-5),
    characteristic_length=0.1,
)


@pytest.fixture(scope="module")
def model():
    return pmcal.KinematicModel(SPEC)


@pmcal.testing.parametrize_with_checks([SPEC])
def test_the_3rpr_passes_the_kit(mechanism, check):
    check(mechanism)


def test_box_samples_are_usable_deterministic_and_inside(model):
    ws = model.workspace()
    a = ws.sample(400, np.random.default_rng(1))
    np.testing.assert_array_equal(a, ws.sample(400, np.random.default_rng(1)))
    assert a.shape == (400, 3)
    assert np.all((a >= LOWER) & (a <= UPPER))
    assert model.usable(a, model.nominal, 0.3, reference=SPEC.home).all()
    g = ws.grid(301)
    np.testing.assert_array_equal(g[:300], ws.grid(300))  # grid(n) is a prefix of grid(n + 1)
    assert ws.contains(g).all()


def test_box_filters_the_singular_plane(model):
    # Similar, aligned triangles: at phi = 0 the three leg lines meet in one point (type II).
    ws = pmcal.BoxWorkspace(model, (-0.1, -0.1, -0.3), (0.1, 0.1, 0.3), 0.3, reference=(0.0, 0.0, 0.25))
    pts = ws._uniform_box(np.random.default_rng(0).uniform(size=(4000, 3)))
    inside = ws.contains(pts)
    assert 0.0 < inside.mean() < 0.6
    assert model.conditioning(pts[inside], model.nominal).min() >= 0.3
    assert np.all(pts[inside, 2] > 0)  # only the assembly mode of the reference (phi > 0)
    assert model.conditioning(np.array([[0.05, -0.02, 0.0]]), model.nominal)[0] < 1e-9
    d = ws.describe()
    assert d["type"] == "box" and d["bounds"]["phi"] == [-0.3, 0.3] and d["units"]["phi"] == "rad"
    assert d["characteristic_length"] == 0.1 and 0 < d["usable_fraction"] < 0.6


def test_box_pickles_without_the_model(model):
    ws = model.workspace()
    clone = pickle.loads(pickle.dumps(ws))
    assert clone._model is None
    pts = ws._uniform_box(np.random.default_rng(2).uniform(size=(500, 3)))
    np.testing.assert_array_equal(clone.contains(pts), ws.contains(pts))
    assert clone.describe() == ws.describe()


@pytest.mark.parametrize(
    "lower, upper, margin, reference, needle",
    [
        ((-0.1, -0.1), (0.1, 0.1), 0.3, None, "3 increasing"),
        ((0.1, -0.1, 0.4), (-0.1, 0.1, 1.0), 0.3, None, "3 increasing"),
        (LOWER, UPPER, 1.2, None, "margin must be in [0, 1)"),
        ((-0.1, -0.1, -0.3), (0.1, 0.1, 0.3), 0.3, (0.0, 0.0, 0.0), "conditioning index"),
    ],
)
def test_box_bad_construction_is_named(model, lower, upper, margin, reference, needle):
    with pytest.raises(pmcal.WorkspaceError, match="test-3rpr") as info:
        pmcal.BoxWorkspace(model, lower, upper, margin, reference=reference)
    assert needle in str(info.value)


class _PlainBox(pmcal.Workspace):
    """A box that does not filter: what a hand-written workspace may forget."""

    margin = 0.3

    def sample(self, n, rng):
        return rng.uniform((-0.1, -0.1, -0.3), (0.1, 0.1, 0.3), size=(n, 3))

    def contains(self, poses):
        return np.ones(np.atleast_2d(poses).shape[0], dtype=bool)

    def grid(self, n):
        return self.sample(n, np.random.default_rng(0))

    def describe(self):
        return {"type": "box", "margin": self.margin}


def test_the_kit_catches_an_unfiltered_workspace():
    spec = dataclasses.replace(SPEC, name="test-3rpr-plain", workspace=lambda context: _PlainBox())
    with pytest.raises(AssertionError, match="less well conditioned than the workspace's margin 0.3"):
        pmcal.testing.check_workspace(spec)


def test_the_kit_tells_how_to_fix_a_workspace_lambda():
    spec = dataclasses.replace(SPEC, name="test-3rpr-lambda", workspace=lambda context: box_workspace(context))
    with pytest.raises(AssertionError, match="module level .*instead of as a lambda"):
        pmcal.testing.check_pickle(spec)
