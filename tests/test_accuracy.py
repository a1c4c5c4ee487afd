"""Accuracy on held-out measurements: pose errors and ISO 9283 AP and RP (SI units: m, rad)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import pmcal
from pmcal.cli import main


def _held_out_with_repeats(model, seed=7, poses=3, visits=6):
    """Repeated visits of commanded poses on the real 5R: readings and measured poses with noise."""
    rng = np.random.default_rng(seed)
    targets = model.workspace().sample(poses, rng)
    commands = model.inverse(targets, model.nominal)  # the controller sends these joints
    real = model.default_real
    rows_q, rows_r, ids = [], [], []
    for i, q in enumerate(commands):
        for _ in range(visits):
            q_actual = q + rng.normal(0.0, 2e-4, 2)  # servo and encoder scatter
            reached = model.forward(q_actual[None, :], real, seed=targets[i : i + 1])[0]
            rows_q.append(q_actual + rng.normal(0.0, 1e-5, 2))
            rows_r.append(reached + rng.normal(0.0, 1e-5, 2))
            ids.append(f"P{i + 1}")
    return pmcal.Measurements(np.array(rows_r), np.array(rows_q), np.full(len(ids), -1), "held-out", None,
                              pose_id=np.array(ids, dtype=object))


def _hand_iso9283(attained, commanded):
    """ISO 9283 7.2.1 and 7.2.2 written out, coordinate by coordinate."""
    n = len(attained)
    xb = sum(p[0] for p in attained) / n
    yb = sum(p[1] for p in attained) / n
    ap = math.sqrt((xb - commanded[0]) ** 2 + (yb - commanded[1]) ** 2)
    l = [math.sqrt((p[0] - xb) ** 2 + (p[1] - yb) ** 2) for p in attained]
    lb = sum(l) / n
    s_l = math.sqrt(sum((v - lb) ** 2 for v in l) / (n - 1))
    return ap, lb + 3 * s_l


def test_evaluate_gives_iso9283_ap_and_rp_equal_to_a_hand_computation(tmp_path, capsys, csv_path, model5r):
    cal = tmp_path / "cal.json"
    assert main(["identify", "planar-5r", str(csv_path), "-o", str(cal)]) == 0
    held = _held_out_with_repeats(model5r)
    path = tmp_path / "held.csv"
    pmcal.write_measurements(path, model5r, held)
    assert "pose_id" in path.read_text().splitlines()[-19]  # the optional column is written
    capsys.readouterr()
    assert main(["evaluate", "planar-5r", "--params", str(cal), "--measurements", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"predicted", "held_out", "accuracy"} <= set(doc)  # the former keys are kept
    iso = doc["accuracy"]["iso9283"]
    assert iso["grouping"] == "pose_id" and [p["pose_id"] for p in iso["poses"]] == ["P1", "P2", "P3"]
    params, _ = pmcal.read_parameters(cal, model5r)
    data = pmcal.read_measurements(path, model5r)
    for entry, nominal_entry in zip(iso["poses"], iso["nominal_poses"]):
        rows = np.flatnonzero(data.pose_id == entry["pose_id"])
        assert entry["visits"] == 6 and entry["lines"] == [int(v) for v in data.lines[rows]]
        attained = [tuple(p) for p in data.poses[rows]]
        for model_params, e in ((params, entry), (model5r.nominal, nominal_entry)):
            # the commanded pose: the model's forward kinematics of the joints sent (the mean reading)
            commanded = model5r.forward(data.joints[rows].mean(axis=0)[None, :], model_params)[0]
            ap, rp = _hand_iso9283(attained, commanded)
            assert e["AP"] == pytest.approx(ap, rel=1e-9, abs=1e-15)
            assert e["RP"] == pytest.approx(rp, rel=1e-9, abs=1e-15)
            np.testing.assert_allclose(e["commanded"], commanded, rtol=1e-12)
        assert 1e-5 < entry["RP"] < 1e-3  # the servo scatter (2e-4 rad) seen through the mechanism
    # calibration shrinks AP: the nominal model's commanded pose is millimetres off
    assert max(p["AP"] for p in iso["poses"]) < 0.2 * min(p["AP"] for p in iso["nominal_poses"])


def test_held_out_pose_errors_are_the_distance_from_the_forward_kinematics_of_the_readings(model5r, run5r):
    held = _held_out_with_repeats(model5r, seed=11, poses=4, visits=2)
    acc = pmcal.held_out_accuracy(model5r, run5r.parameters, held)
    predicted = model5r.forward(held.joints, run5r.parameters, seed=held.poses)
    err = np.linalg.norm(predicted - held.poses, axis=1)
    for key, value in (("mean", err.mean()), ("rms", np.sqrt(np.mean(err**2))), ("max", err.max()),
                       ("p95", np.percentile(err, 95))):
        assert acc["calibrated"]["position"][key] == pytest.approx(value, rel=1e-12)
    np.testing.assert_allclose([r["position"] for r in acc["rows"]], err, rtol=1e-12)
    assert acc["calibrated"]["position"]["rms"] < 0.2 * acc["nominal"]["position"]["rms"]
    assert "orientation" not in acc["calibrated"]  # the 5R's pose has no angle


def test_repeats_by_joint_tolerance(model5r):
    held = _held_out_with_repeats(model5r, seed=3, poses=2, visits=3)
    plain = pmcal.Measurements(held.poses, held.joints, held.leg, "held")
    assert pmcal.repeat_groups(plain) == []
    groups = pmcal.repeat_groups(plain, tolerance=0.01)
    assert [list(rows) for _, rows in groups] == [[0, 1, 2], [3, 4, 5]]
    with pytest.raises(pmcal.DataError, match="repeat tolerance"):
        pmcal.repeat_groups(plain, tolerance=-1.0)


def test_gough_held_out_orientation_errors_and_iso_angles():
    from scipy.spatial.transform import Rotation

    model = pmcal.build_model("gough")
    rng = np.random.default_rng(5)
    targets = model.workspace().sample(2, rng)
    commands = model.inverse(targets, model.nominal)
    rows_q, rows_r, ids = [], [], []
    for i, q in enumerate(commands):
        for _ in range(4):
            q_actual = q + rng.normal(0.0, 2e-6, 6)
            reached = model.forward(q_actual[None, :], model.default_real, seed=targets[i : i + 1])[0]
            rows_q.append(q_actual)
            rows_r.append(reached + np.r_[rng.normal(0, 1e-5, 3), rng.normal(0, 1e-4, 3)])
            ids.append(f"G{i}")
    held = pmcal.Measurements(np.array(rows_r), np.array(rows_q), np.full(8, -1), "held", None, pose_id=np.array(ids, object))
    acc = pmcal.held_out_accuracy(model, model.default_real, held)
    predicted = model.forward(held.joints, model.default_real, seed=held.poses)
    angle = (Rotation.from_euler("xyz", predicted[:, 3:]).inv() * Rotation.from_euler("xyz", held.poses[:, 3:])).magnitude()
    np.testing.assert_allclose([r["orientation"] for r in acc["rows"]], angle, rtol=1e-9)
    assert acc["calibrated"]["orientation"]["unit"] == "rad" and acc["calibrated"]["orientation"]["max"] < 1e-3
    for entry in acc["iso9283"]["poses"]:
        rows = np.flatnonzero(held.pose_id == entry["pose_id"])
        commanded = model.forward(held.joints[rows].mean(axis=0)[None, :], model.default_real)[0]
        for k, name in enumerate("abc"):  # ISO 9283: AP_a = mean(a_j) - a_c, RP_a = 3 S_a
            a = held.poses[rows, 3 + k]
            assert entry["AP_angles"][name] == pytest.approx(a.mean() - commanded[3 + k], abs=1e-12)
            assert entry["RP_angles"][name] == pytest.approx(3 * np.std(a, ddof=1), rel=1e-9)
        ap, rp = _hand_iso9283_3d(held.poses[rows, :3], commanded[:3])
        assert entry["AP"] == pytest.approx(ap, rel=1e-9) and entry["RP"] == pytest.approx(rp, rel=1e-9)


def _hand_iso9283_3d(attained, commanded):
    bary = attained.mean(axis=0)
    l = np.sqrt(((attained - bary) ** 2).sum(axis=1))
    return float(np.sqrt(((bary - commanded) ** 2).sum())), float(l.mean() + 3 * np.sqrt(((l - l.mean()) ** 2).sum() / (len(l) - 1)))
