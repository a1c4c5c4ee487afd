"""Shared fixtures."""

from __future__ import annotations

import pytest

import pmcal
from pmcal._io import write_measurements
from pmcal._pipeline import CalibrationProtocol
from pmcal._simulation import VirtualMechanism


@pytest.fixture(scope="session")
def model5r() -> pmcal.KinematicModel:
    """The planar 5R's numeric model (built once)."""
    return pmcal.build_model("planar-5r")


@pytest.fixture(scope="session")
def run5r(model5r):
    """An in-memory divide-and-conquer calibration of the 5R (seed 0)."""
    return CalibrationProtocol(model5r, seed=0).run(VirtualMechanism(model5r))


@pytest.fixture()
def csv_path(tmp_path, model5r, run5r):
    """The measurements of ``run5r`` written to a CSV file."""
    path = tmp_path / "meas.csv"
    write_measurements(path, model5r, run5r.measurements)
    return path
