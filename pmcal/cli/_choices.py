"""The options that name an extension: ``--strategy``, ``--method``, ``--criterion``.

Their values are looked up in the extension tables (:data:`pmcal.STRATEGIES`,
:data:`pmcal.ESTIMATORS`, the design criteria), so a strategy, estimator or criterion a plugin
registers is accepted like a built-in one; an unknown name is refused with the known ones.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from ..exceptions import DataError

__all__ = ["add_strategy", "add_method", "add_criterion"]


def _checked(lookup: Callable[[str], Any], extra: tuple[str, ...] = ()) -> Callable[[str], str]:
    def check(value: str) -> str:
        if value in extra:
            return value
        try:
            lookup(value)
        except DataError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value

    check.__name__ = "name"
    return check


def add_strategy(p: argparse.ArgumentParser, *, default: str, both: bool = False) -> None:
    """``--strategy NAME`` (with ``both`` for divide and conquer and the traditional method)."""
    from .._strategies import STRATEGIES

    names = ", ".join(sorted(STRATEGIES))
    extra = ("both",) if both else ()
    help_both = "; both: divide-and-conquer and traditional side by side" if both else ""
    p.add_argument("--strategy", type=_checked(STRATEGIES.lookup, extra), default=default, metavar="NAME",
                   help=f"calibration strategy: {names}, or one a plugin provides{help_both} (default: {default})")


def add_method(p: argparse.ArgumentParser) -> None:
    """``--method NAME``: the estimator."""
    from .._estimators import ESTIMATORS

    names = ", ".join(sorted(ESTIMATORS))
    p.add_argument("--method", type=_checked(ESTIMATORS.lookup), default="gauss-newton", metavar="NAME",
                   help=f"least-squares estimator: {names}, or one a plugin provides (default: gauss-newton)")


def add_criterion(p: argparse.ArgumentParser) -> None:
    """``--criterion NAME``: the pose-design criterion."""
    from .._criteria import CRITERIA, get_criterion

    names = ", ".join(CRITERIA)
    p.add_argument("--criterion", type=_checked(get_criterion), default="O1", metavar="NAME",
                   help=f"pose-design criterion: {names} (O1: the paper's observability index, D-optimal; I: the mean "
                        "predicted positioning error over the workspace; O2..O5: the other observability indices), or "
                        "one a plugin provides (default: O1)")
