"""Deprecation helpers: module aliases that keep old import paths working, with a warning."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

__all__ = ["moved_module", "warn_deprecated"]


def warn_deprecated(message: str, stacklevel: int = 3) -> None:
    """Emit a :class:`DeprecationWarning` pointing at the caller's caller."""
    warnings.warn(message, DeprecationWarning, stacklevel=stacklevel)


def moved_module(old: str, new: str) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for a deprecated module whose contents moved to ``new``.

    Every attribute read through the old module warns once per access site, naming where
    the name lives now: the public ``pmcal`` namespace when it is re-exported there, otherwise
    the private module (which may change without notice).

    Parameters
    ----------
    old : str
        The deprecated module's name (``"pmcal.io"``).
    new : str
        The module that holds the code now (``"pmcal._io"``).
    """

    def __getattr__(name: str) -> Any:
        if name.startswith("__") and name.endswith("__"):
            raise AttributeError(name)
        module = importlib.import_module(new)
        try:
            value = getattr(module, name)
        except AttributeError:
            raise AttributeError(f"module {old!r} has no attribute {name!r}") from None
        import pmcal

        where = f"pmcal.{name}" if name in pmcal.__all__ else f"{new}.{name} (private: it may change without notice)"
        warn_deprecated(f"the module {old} is deprecated: use {where}")
        return value

    def __dir__() -> list[str]:
        return sorted(n for n in dir(importlib.import_module(new)) if not n.startswith("_"))

    return __getattr__, __dir__
