"""The former top-level names of the reference plugins (``pmcal_planar5r``, ``pmcal_gough``)."""

from __future__ import annotations

import importlib
import sys
import warnings

__all__ = ["alias"]


def alias(old: str, new: str) -> None:
    """Make the module ``old`` the module ``new`` (same objects), with a DeprecationWarning.

    Its submodules are aliased too (``pmcal_gough._workspace`` is
    ``pmcal_plugins.gough._workspace``), so no class or spec exists twice.

    Parameters
    ----------
    old : str
        The deprecated module name being imported.
    new : str
        Where the plugin lives now.
    """
    # stacklevel 4: alias -> the old module's body -> importlib -> the importing line
    warnings.warn(f"the module {old} is deprecated: import {new} (the entry point name is unchanged)",
                  DeprecationWarning, stacklevel=4)
    importlib.import_module(new)
    for name, sub in list(sys.modules.items()):
        if name == new or name.startswith(new + "."):
            sys.modules[old + name[len(new):]] = sub
