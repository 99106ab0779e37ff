"""The ``dragnet`` command line.

Each subcommand lives in its own module with a ``register(subparsers)`` function that adds its
parser and sets ``func`` (called with the parsed arguments, returns an exit code). To add a
command, write ``dragnet/cli/_name.py`` and add its module name to :data:`COMMANDS`.

Importing this package is cheap: gmsh, dolfinx and friends are imported inside the command
functions only.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from dragnet import __version__

__all__ = ["COMMANDS", "build_parser", "main"]

#: Modules of :mod:`dragnet.cli` that register a subcommand, in the order ``--help`` lists them.
COMMANDS = (
    "_mesh",
    "_solve",
    "_convergence",
    "_generate",
    "_demo",
    "_train",
    "_evaluate",
)

#: Exit code of a bad user input (as argparse uses for a bad command line).
EXIT_USAGE = 2
#: a file that cannot be read or written (1 means "cases failed" / "incomplete" for generate)
EXIT_IO = 4

log = logging.getLogger("dragnet.cli")


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit code 2) instead of usage + error."""

    def error(self, message):
        """Print ``prog: error: message`` on stderr and exit with code 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    from ._common import verbosity_parent

    parser = ArgumentParser(
        prog="dragnet",
        description=(
            "Pore-scale Stokes drag on spheres in SC/BCC/FCC unit cells, coarse-grid drag "
            "weights and a neural drag law for DEM. SI units throughout (metres)."
        ),
        parents=[verbosity_parent(top_level=True)],
        epilog="Run 'dragnet COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--version", action="version", version=f"dragnet {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


def _setup_logging(verbose: int) -> None:
    """One stderr handler on the root logger, its level set by ``-v``.

    The level sits on the handler, not only on the root logger: the JIT compilation of a form
    (ffcx through cffi and distutils) lowers the root logger's level to INFO while it runs and
    ffcx adds a handler of its own, which printed the compiler's command lines on the first
    solve of a form. With this handler in place first, that handler is never added.
    """
    level = logging.WARNING if verbose <= 0 else logging.INFO if verbose == 1 else logging.DEBUG
    fmt = "%(message)s" if verbose <= 0 else "%(asctime)s %(levelname)s %(name)s: %(message)s"
    root = logging.getLogger()
    mine = [h for h in root.handlers if getattr(h, "_dragnet_cli", False)]
    if not mine:
        h = logging.StreamHandler(sys.stderr)
        h._dragnet_cli = True
        root.addHandler(h)
        mine = [h]
    for h in mine:
        if h.stream is not sys.stderr:  # replaced since (an in-process caller capturing it)
            h.setStream(sys.stderr)
        h.setLevel(level)
        h.setFormatter(logging.Formatter(fmt))
    if verbose > 0:
        root.setLevel(level)


def main(argv: list[str] | None = None) -> int:
    """Run the ``dragnet`` command line; returns the exit code.

    A bad user input (any :class:`ValueError`, e.g. a
    :class:`dragnet.unitcells.PlacementError`) prints a one-line error on stderr and returns 2;
    a file that cannot be read or written (:class:`OSError`) one line and 4.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    verbose = getattr(args, "verbose", 0) or 0
    _setup_logging(verbose)
    try:
        return int(args.func(args) or 0)
    except ValueError as err:
        if verbose > 1:
            log.exception("bad input")
        msg = _name_the_option(parser, args, " ".join(str(err).split()))  # one line
        print(f"dragnet {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        # a file that cannot be read or written: one line, not a traceback
        if verbose > 1:
            log.exception("file error")
        msg = " ".join(str(err).split())
        if err.filename is not None:  # say which option gave the file
            for dest, opt in _options(parser, args).items():
                if str(getattr(args, dest, None)) == str(err.filename):
                    msg = f"{opt}: {msg}"
                    break
        print(f"dragnet {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_IO
    except KeyboardInterrupt:
        print(f"dragnet {args.command}: interrupted", file=sys.stderr)
        return 130


def _options(parser, args) -> dict:
    """``dest -> --option`` of the command that ran (its long option strings)."""
    for action in parser._actions:  # argparse keeps the subcommands in this one action
        if isinstance(action, argparse._SubParsersAction):
            sub = action.choices.get(args.command)
            if sub is None:
                break
            return {
                a.dest: max(a.option_strings, key=len)
                for a in sub._actions
                if a.option_strings and a.dest != "help"
            }
    return {}


def _name_the_option(parser, args, msg: str) -> str:
    """``mu=0.0 must be ...`` (a library parameter) as ``--mu=0.0 must be ...``."""
    head, sep, rest = msg.partition("=")
    if sep and head.isidentifier():
        opt = _options(parser, args).get(head)
        if opt is not None:
            return f"{opt}={rest}"
    return msg
