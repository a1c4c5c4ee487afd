"""The mechanism argument shared by the commands, with ``--fix``."""

from __future__ import annotations

import argparse
from typing import Any

from .._model import KinematicModel
from .._registry import build_model


def add_mechanism_arguments(p: argparse.ArgumentParser, *, fix: bool = True) -> None:
    """The positional ``mechanism`` and, for commands that identify or design, ``--fix``."""
    p.add_argument("mechanism", help="registered mechanism name (see `pmcal list`)")
    if fix:
        p.add_argument("--fix", default=None, metavar="NAMES",
                       help="comma-separated parameter names held at their nominal values in every leg (not "
                            "identified, no variance); '' identifies every parameter; default: the plugin's fixed ones")


def add_repeat_tolerance(p: argparse.ArgumentParser) -> None:
    """``--repeat-tol S``: group held-out rows without ``pose_id`` into repeated visits (ISO 9283)."""
    p.add_argument("--repeat-tol", type=float, default=None, metavar="S",
                   help="without a pose_id column: rows whose joint readings agree within S (rad or m) are repeated "
                        "visits of one commanded pose (ISO 9283 AP and RP); default: only pose_id groups visits")


def model_from(args: argparse.Namespace) -> KinematicModel:
    """The registered mechanism's model, with the ``--fix`` parameters held fixed."""
    model = build_model(args.mechanism)
    fix = getattr(args, "fix", None)
    if fix is not None:
        model = model.with_fixed([n.strip() for n in fix.split(",") if n.strip()])
    return model


def provenance_of(args: argparse.Namespace, model: KinematicModel, **inputs: str | None) -> dict[str, Any]:
    """The provenance record of a file a command writes: its command line and input files by role."""
    from .._provenance import input_digests, provenance

    files = [(role.replace("_", " "), path) for role, path in inputs.items() if path is not None]
    return provenance(model, inputs=input_digests(files), command=getattr(args, "argv", None))
