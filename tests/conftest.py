"""Shared fixtures."""

from __future__ import annotations

import pytest

import pmcal


@pytest.fixture(scope="session")
def model5r() -> pmcal.KinematicModel:
    """The planar 5R's numeric model (built once)."""
    return pmcal.build_model("planar-5r")
