"""The fast paths give the numbers of the general ones: single-pose FK and IK, legs evaluated together."""

from __future__ import annotations

import numpy as np
import pytest

import pmcal
from pmcal.exceptions import ConvergenceError


@pytest.fixture(scope="module")
def gough():
    return pmcal.build_model("gough")


def test_single_pose_fk_equals_batch(gough):
    poses = gough.workspace().sample(40, np.random.default_rng(4))
    q = gough.inverse(poses, gough.nominal)
    batch = gough.forward(q, gough.nominal, seed=poses + 0.002)
    single = np.vstack([gough.forward(q[i : i + 1], gough.nominal, seed=poses[i] + 0.002) for i in range(len(q))])
    np.testing.assert_allclose(single, batch, rtol=0, atol=1e-12)
    np.testing.assert_allclose(single, poses, rtol=0, atol=1e-12)


def test_single_pose_fk_failure_named(gough):
    q = gough.inverse(np.array([gough.spec.home]), gough.nominal)
    q[0, 2] = np.nan  # the scalar Newton gives up; the batch path names the row
    with pytest.raises(ConvergenceError, match="row"):
        gough.forward(q, gough.nominal)


@pytest.mark.parametrize("name", ["planar-5r", "gough"])
def test_legs_together_equal_one_by_one(name):
    model = pmcal.build_model(name)
    poses = model.workspace().sample(300, np.random.default_rng(1))
    q = model.inverse(poses, model.nominal)
    for k in range(model.n_legs):
        assert np.array_equal(q[:, k], model.inverse_leg(k, poses, model.nominal.array[k]))
        d = model.derivatives(poses, q[:, k], model.nominal.array[k])
        F, Fq, Fr = model._stacked(poses, q, [model.nominal.array[j] for j in range(model.n_legs)])
        assert np.array_equal(F[:, k], d.f) and np.array_equal(Fq[:, k], d.f_q) and np.array_equal(Fr[:, k], d.f_r)
    one = np.vstack([model.inverse(p[None], model.nominal) for p in poses[:20]])
    assert np.array_equal(one, q[:20])
