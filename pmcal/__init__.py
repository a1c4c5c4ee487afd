"""pmcal: kinematic calibration of symmetric parallel mechanisms, leg by leg.

The public API is re-exported here; modules whose names start with ``_`` are private.
All quantities are SI (metres, radians).
"""

from __future__ import annotations

from .exceptions import (
    ConvergenceError,
    DataError,
    DuplicateMechanismError,
    IdentifiabilityError,
    KinematicsError,
    MeasurementFileError,
    NotFittedError,
    ParameterFileError,
    PluginError,
    PluginLoadError,
    PluginWarning,
    PmcalError,
    PmcalWarning,
    SpecError,
    UnknownMechanismError,
    UnreachablePoseError,
    WorkspaceError,
)
from .model import KinematicModel, LegDerivatives, build_model
from .parameters import ParameterSet
from .plugin import hookimpl, hookspec
from .registry import PluginFailure, PluginInfo, Registry, get_mechanism, get_registry, list_mechanisms
from .structure import mechanism_graph, mobility
from .types import Coordinate, IKBranch, Joint, LegData, LegTemplate, MechanismSpec, NoiseModel, Parameter
from .workspace import DiscWorkspace, Workspace, inscribed_radius, maximal_inscribed_disc

__version__ = "0.1.0"

__all__ = [
    "__version__",
    # plugin contract
    "hookimpl",
    "hookspec",
    "Coordinate",
    "Parameter",
    "IKBranch",
    "Joint",
    "LegTemplate",
    "LegData",
    "MechanismSpec",
    "NoiseModel",
    # discovery
    "Registry",
    "PluginInfo",
    "PluginFailure",
    "get_registry",
    "get_mechanism",
    "list_mechanisms",
    # numeric model
    "KinematicModel",
    "LegDerivatives",
    "ParameterSet",
    "build_model",
    "mechanism_graph",
    "mobility",
    # workspaces
    "Workspace",
    "DiscWorkspace",
    "inscribed_radius",
    "maximal_inscribed_disc",
    # errors
    "PmcalError",
    "PluginError",
    "PluginLoadError",
    "DuplicateMechanismError",
    "UnknownMechanismError",
    "SpecError",
    "KinematicsError",
    "UnreachablePoseError",
    "ConvergenceError",
    "WorkspaceError",
    "IdentifiabilityError",
    "NotFittedError",
    "DataError",
    "MeasurementFileError",
    "ParameterFileError",
    "PmcalWarning",
    "PluginWarning",
]
