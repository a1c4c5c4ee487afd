"""Deprecated name of the planar 5R reference plugin: import :mod:`pmcal_plugins.planar5r`."""

from pmcal_plugins._moved import alias

alias(__name__, "pmcal_plugins.planar5r")
