"""The public surface is pinned: a change to it must be deliberate (update this list)."""

from __future__ import annotations

import pmcal
import pmcal.hookspecs

PUBLIC = sorted([
    'BoxWorkspace', 'COMMON', 'identify_batch', 'predicted_covariance', 'validate_measurements', 'predicted_error_map',
    'CalibrationProtocol', 'CalibrationReport', 'CalibrationResult', 'ConvergenceError', 'Coordinate',
    'DataError', 'DesignResult', 'DiscWorkspace', 'DuplicateMechanismError', 'IKBranch',
    'IdentifiabilityError', 'IdentifiabilityReport', 'IdentificationResult', 'Joint', 'KinematicModel',
    'KinematicsError', 'LegData', 'LegDerivatives', 'LegIdentifier', 'LegOutcome', 'LegTemplate',
    'MeasurementFileError', 'MeasurementSource', 'Measurements', 'MechanismSpec', 'MonteCarloResult',
    'NoiseModel', 'NotFittedError', 'Parameter', 'ParameterFileError', 'ParameterSet', 'PluginError',
    'PluginFailure', 'PluginInfo', 'PluginLoadError', 'PluginWarning', 'PmcalError', 'PmcalWarning',
    'Registry', 'SerialExecutor', 'SpecError', 'StrategyStatistics', 'UnknownMechanismError',
    'UnreachablePoseError', 'VirtualMechanism', 'Workspace', 'WorkspaceError', '__version__', 'accuracy',
    'build_model', 'design_plan', 'disturbed_parameters', 'error_sensitivity', 'evaluate_parameters',
    'exchange_design', 'exhaustive_design', 'get_mechanism', 'get_registry', 'hookimpl', 'hookspec',
    'identifiability', 'identify', 'identify_measurements', 'inscribed_radius', 'list_mechanisms',
    'maximal_inscribed_disc', 'mechanism_graph', 'mobility', 'monte_carlo', 'naive_exchange_design',
    'observability_indices', 'positioning_errors', 'predicted_errors', 'prediction_matrix',
    'read_measurements', 'read_parameters', 'write_measurements', 'write_parameters', 'write_plan',
])


def test_public_surface_is_pinned():
    assert sorted(pmcal.__all__) == PUBLIC
    for name in PUBLIC:
        assert hasattr(pmcal, name), name


def test_every_public_callable_is_documented():
    missing = [n for n in PUBLIC if n not in ("__version__", "COMMON") and not (getattr(pmcal, n).__doc__ or "").strip()]
    assert missing == []


def test_every_hook_is_documented():
    hooks = [n for n in dir(pmcal.hookspecs) if n.startswith("pmcal_")]
    assert hooks == ["pmcal_mechanisms"]
    for n in hooks:
        doc = getattr(pmcal.hookspecs, n).__doc__
        assert doc and "Returns" in doc


def test_every_exception_derives_from_the_base():
    import inspect

    import pmcal.exceptions as exc

    for name, obj in inspect.getmembers(exc, inspect.isclass):
        if obj.__module__ != exc.__name__:
            continue
        if issubclass(obj, Warning):
            assert issubclass(obj, pmcal.PmcalWarning), name
        else:
            assert issubclass(obj, pmcal.PmcalError), name
        assert obj.__doc__, name
