"""The mechanism argument shared by the commands, with ``--fix``."""

from __future__ import annotations

import argparse

from .._model import KinematicModel
from .._registry import build_model


def add_mechanism_arguments(p: argparse.ArgumentParser, *, fix: bool = True) -> None:
    """The positional ``mechanism`` and, for commands that identify or design, ``--fix``."""
    p.add_argument("mechanism", help="registered mechanism name (see `pmcal list`)")
    if fix:
        p.add_argument("--fix", default=None, metavar="NAMES",
                       help="comma-separated parameter names held at their nominal values in every leg (not "
                            "identified, no variance); '' identifies every parameter; default: the plugin's fixed ones")


def model_from(args: argparse.Namespace) -> KinematicModel:
    """The registered mechanism's model, with the ``--fix`` parameters held fixed."""
    model = build_model(args.mechanism)
    fix = getattr(args, "fix", None)
    if fix is not None:
        model = model.with_fixed([n.strip() for n in fix.split(",") if n.strip()])
    return model
