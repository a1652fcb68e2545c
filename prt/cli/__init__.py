"""The ``prt`` command line: a thin layer over the library.

Each subcommand lives in its own module in this package and exposes
``register(subparsers)``, which adds its parser (:func:`prt.cli.options.add_command`) and
sets ``func`` (called with the parsed arguments, returning an exit code or None).
Subcommands share options and loaders through :mod:`prt.cli.options` and
:mod:`prt.cli.viewing`, never by importing each other. A library
:class:`prt.errors.ParamError` is reported with the flag of its parameter. Exit codes: 0 success, 1 failure (a
:class:`prt.errors.PrtError`, printed as one line without a traceback), 2 usage errors
(argparse), 130 on Ctrl-C (also when a library's cleanup fails on what the interrupt
left: :func:`prt.errors.interrupted`).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from prt import __version__
from prt.cli.options import Formatter, flag_of
from prt.errors import ParamError, PrtError, interrupted

#: Subcommand modules, in the order ``prt --help`` lists them (pipeline order).
COMMANDS = ("precompute", "compress", "light", "render", "relight", "export", "view", "demo")

log = logging.getLogger("prt")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="prt", formatter_class=Formatter,
        description="Spherical-harmonics precomputed radiance transfer.",
        epilog="examples:\n  prt demo\n  prt precompute scenes/bunny.toml -o out/bunny.npz\n"
               "  prt light scenes/envmaps/grace.exr --order 5 -o out/grace.json\n"
               "  prt render scenes/bunny.toml --transfer out/bunny.npz -o out/bunny.png\n"
               "\nrun 'prt COMMAND --help' for each command's options.",
    )
    parser.add_argument("--version", action="version", version=f"prt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"prt.cli.{name}")
        except ModuleNotFoundError as exc:  # a command not built yet: leave it out
            if exc.name != f"prt.cli.{name}":
                raise
            continue
        module.register(sub)
    return parser


def _configure_logging(args: argparse.Namespace) -> None:
    level = logging.INFO
    if getattr(args, "quiet", False):
        level = logging.WARNING
    if getattr(args, "verbose", False):
        level = logging.DEBUG
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _run(argv)
    except BaseException as exc:  # also in the imports of the commands' modules (numpy
        if interrupted(exc):  # turns a Ctrl-C in its own import into an ImportError)
            return _interrupted()
        raise


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    _configure_logging(args)
    try:
        code = args.func(args)
    except Exception as exc:
        return _failed(args, exc)
    return int(code or 0)


def _interrupted() -> int:
    print("prt: interrupted", file=sys.stderr)
    return 130


def _failed(args: argparse.Namespace, exc: Exception) -> int:
    """The exit code of a command that raised ``exc``, its one line said; an error that
    is not the user's (a bug) goes on as a traceback."""
    if interrupted(exc):  # cleanup code that failed while a Ctrl-C unwound the stack
        return _interrupted()
    if isinstance(exc, ParamError):  # the library names the parameter; say the flag
        flag = flag_of(getattr(args, "parser", None), exc.param)
        print(f"prt: error: {exc.renamed(flag) if flag else exc}", file=sys.stderr)
    elif isinstance(exc, PrtError):
        print(f"prt: error: {exc}", file=sys.stderr)
    elif isinstance(exc, OSError):
        # a file system failure the library did not anticipate (a read-only or missing
        # folder, a full disk): name the file, no traceback
        name = exc.filename2 or exc.filename
        what = f"{name}: " if name else ""
        print(f"prt: error: {what}{exc.strerror or exc} (is the folder writable, is the disk "
              f"full?)", file=sys.stderr)
    elif isinstance(exc, MemoryError):
        # numpy's _ArrayMemoryError is a MemoryError: an absurd size or sample count
        print("prt: error: out of memory; reduce the image size, samples, order or mesh "
              "resolution", file=sys.stderr)
    else:
        raise exc
    return 1

