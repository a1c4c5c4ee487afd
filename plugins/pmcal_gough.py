"""Deprecated name of the Gough-Stewart reference plugin: import :mod:`pmcal_plugins.gough`."""

from pmcal_plugins._moved import alias

alias(__name__, "pmcal_plugins.gough")
