"""The ``pmcal`` command line. All quantities are SI: metres and radians.

Each subcommand lives in a module of this package exposing ``register(subparsers)``, which
adds its parser and sets ``func(args) -> int`` (the exit status). Errors pmcal knows about are
printed as one plain line naming what is wrong, with exit status 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from ..exceptions import PmcalError

__all__ = ["main", "build_parser"]

_DESCRIPTION = (
    "pmcal: kinematic calibration of symmetric parallel mechanisms by a divide-and-conquer "
    "strategy. All quantities are SI units: metres (m) and radians (rad)."
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    from . import _bench, _export, _files, _info, _machine, _report, _simulate

    modules = [_info, _simulate, _files, _machine, _report, _export, _bench]
    parser = argparse.ArgumentParser(prog="pmcal", description=_DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"pmcal {_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what pmcal does on standard error (-v: steps, -vv: details)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in modules:
        module.register(sub)
    return parser


def _version() -> str:
    import pmcal

    return pmcal.__version__


class _StderrHandler(logging.StreamHandler):
    """Writes to the ``sys.stderr`` of the moment (so a redirected stderr is honoured)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def _configure_logging(verbosity: int) -> None:
    """Show pmcal's log records on standard error: warnings always, more with ``-v``."""
    logger = logging.getLogger("pmcal")
    logger.setLevel(logging.WARNING if not verbosity else logging.INFO if verbosity == 1 else logging.DEBUG)
    if not any(isinstance(h, _StderrHandler) for h in logger.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("pmcal: %(levelname)s: %(message)s"))
        logger.addHandler(handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = ["pmcal", *argv]  # the command line, for the provenance of the files written
    _configure_logging(args.verbose)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except PmcalError as exc:
        print(f"pmcal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except NotImplementedError as exc:  # a combination pmcal does not support yet, said plainly
        print(f"pmcal {args.command}: not implemented: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        print("pmcal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
