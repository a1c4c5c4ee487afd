"""The hooks a pmcal plugin may implement. Each docstring is the hook's documentation."""

from __future__ import annotations

from collections.abc import Sequence

from ._types import MechanismSpec
from .plugin import hookspec


@hookspec
def pmcal_mechanisms() -> Sequence[MechanismSpec]:
    """Return the mechanisms this plugin provides.

    Returns
    -------
    sequence of MechanismSpec
        One :class:`pmcal.MechanismSpec` per mechanism. Each is validated when it is
        registered: every symbol its expressions use must be declared (pose coordinates, the
        joint reading, the leg's parameters), and every leg must give a finite nominal value to
        every parameter. A spec that fails validation is rejected with a message naming the
        plugin, the leg and the symbol; the other mechanisms keep working.

    Notes
    -----
    Mechanism names must be unique across all installed plugins; a duplicate is rejected
    naming every provider. The hook is called once per process, lazily, when a mechanism is
    first asked for.
    """
