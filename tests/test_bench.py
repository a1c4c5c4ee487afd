"""The benchmark suite runs, returns well-formed entries, and its hand-written kernels agree."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pmcal import _bench as bench
from pmcal import build_model


@pytest.fixture(scope="module")
def quick_results():
    return bench.run_benchmarks(quick=True)


def test_quick_entries(quick_results):
    assert len(quick_results) >= 6
    for r in quick_results:
        assert set(r) == {"name", "baseline", "ratio", "detail"}
        assert isinstance(r["name"], str) and isinstance(r["baseline"], str) and isinstance(r["detail"], str)
        assert math.isfinite(r["ratio"]) and r["ratio"] > 0.0
    names = [r["name"] for r in quick_results]
    assert len(set(names)) == len(names)


def test_quick_checks_reported(quick_results):
    by = {r["name"]: r["detail"] for r in quick_results}
    assert "designs equal: True" in by["pose design: exchange with rank-one updates"]
    assert "designs equal: True" in by["pose design: exchange with rank-one updates (whole design)"]
    assert "same candidate added: True" in by["pose design: one exchange add-step"]
    assert "equal to 1e-12: True" in by["framework overhead: identification_jacobian"]


def test_hand_kernels_equal_pmcal():
    model = build_model("planar-5r")
    poses = model.workspace().sample(2000, np.random.default_rng(3))
    for k in range(model.n_legs):
        phi = model.nominal.array[k]
        q = model.inverse_leg(k, poses, phi)
        np.testing.assert_allclose(bench.hand_ik_5r(poses, phi), q, rtol=0, atol=1e-12)
        C = model.identification_jacobian(k, poses, phi, q=q)
        np.testing.assert_allclose(bench.hand_jacobian_5r(poses, q, phi), C, rtol=1e-12, atol=1e-12)


def test_cable_array_jacobian():
    from pmcal._model import KinematicModel

    model = KinematicModel(bench.cable_array_spec(7))
    poses = model.workspace().sample(5, np.random.default_rng(0))
    ax, ay, rho0 = model.nominal.array[2]
    C = model.identification_jacobian(2, poses, model.nominal.array[2])
    d = np.hypot(poses[:, 0] - ax, poses[:, 1] - ay)  # q = d - rho0
    expect = np.column_stack([-(poses[:, 0] - ax) / d, -(poses[:, 1] - ay) / d, -np.ones(5)])
    np.testing.assert_allclose(C, expect, atol=1e-12)


def test_cli_bench_json(capsys, monkeypatch):
    from pmcal import cli

    canned = [{"name": "x", "baseline": "y", "ratio": 2.0, "detail": "z"}]
    monkeypatch.setattr(bench, "run_benchmarks", lambda quick=False, progress=False: canned)
    assert cli.main(["bench", "--quick"]) == 0
    assert "ratio" in capsys.readouterr().out
    assert cli.main(["bench", "--quick", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["results"] == canned
    assert {"python", "numpy", "cpu_count"} <= set(doc["machine"])


def test_cli_bench_json_real(capsys):
    from pmcal import cli

    assert cli.main(["bench", "--quick", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["results"]) >= 6
    assert all(math.isfinite(r["ratio"]) for r in doc["results"])
