"""Old module paths keep working, with a DeprecationWarning naming the new place."""

from __future__ import annotations

import importlib

import pytest

import pmcal

OLD = ["types", "model", "parameters", "measurements", "registry", "workspace", "design", "identification",
       "protocol", "calibrate", "montecarlo", "simulation", "evaluation", "io", "structure", "executors", "bench"]


def test_old_public_names_warn_and_resolve_to_the_same_object():
    module = importlib.import_module("pmcal.io")
    with pytest.warns(DeprecationWarning, match=r"pmcal\.io is deprecated: use pmcal\.read_measurements"):
        fn = module.read_measurements
    assert fn is pmcal.read_measurements


@pytest.mark.parametrize("old", OLD)
def test_every_old_module_still_imports(old):
    module = importlib.import_module(f"pmcal.{old}")
    assert dir(module), old
    with pytest.raises(AttributeError, match="has no attribute"):
        module.no_such_name  # noqa: B018


def test_a_private_helper_is_named_as_private():
    module = importlib.import_module("pmcal.io")
    with pytest.warns(DeprecationWarning, match="private"):
        module.measurement_columns  # noqa: B018
