"""Deprecated alias of a private module: import its public names from :mod:`pmcal` instead."""

from ._deprecation import moved_module

__getattr__, __dir__ = moved_module(__name__, "pmcal._evaluation")
