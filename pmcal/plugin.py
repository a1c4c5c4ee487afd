"""The markers a plugin uses: ``hookimpl`` to implement a hook, ``hookspec`` for the specs.

A mechanism plugin is a module exposed under the ``pmcal`` entry-point group::

    # pyproject.toml of the plugin's distribution
    [project.entry-points.pmcal]
    my-mechanism = "my_package.plugin"

    # my_package/plugin.py
    import pmcal

    @pmcal.hookimpl
    def pmcal_mechanisms():
        return [pmcal.MechanismSpec(...)]
"""

from __future__ import annotations

import pluggy

PROJECT_NAME = "pmcal"
ENTRY_POINT_GROUP = "pmcal"



#: Decorator marking pmcal's hook specifications (used in :mod:`pmcal.hookspecs` only).
hookspec = pluggy.HookspecMarker(PROJECT_NAME)
#: Decorator marking a plugin's implementation of a pmcal hook. Use it on module-level functions
#: named after the hook (``pmcal_mechanisms``); pluggy's options (``tryfirst``, ``trylast``,
#: ``hookwrapper``, ``optionalhook``) are accepted.
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)

__all__ = ["PROJECT_NAME", "ENTRY_POINT_GROUP", "hookspec", "hookimpl"]
