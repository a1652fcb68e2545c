"""The ``prt`` command line: a thin layer over the library.

Each subcommand lives in its own module in this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with the parsed
arguments, returning an exit code or None). Exit codes: 0 success, 1 failure (a
:class:`prt.errors.PrtError`, printed as one line without a traceback), 2 usage errors
(argparse), 130 on Ctrl-C.
"""

import argparse
import importlib
import logging
import sys

from prt import __version__
from prt.errors import PrtError

#: Subcommand modules, in the order ``prt --help`` lists them (pipeline order).
COMMANDS = ("precompute", "light", "render", "relight", "demo")

log = logging.getLogger("prt")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keep hand-written examples in epilogs; show defaults that say something.

    Unlike argparse's ArgumentDefaultsHelpFormatter, options whose default is None or
    False (optional values, plain flags) get no "(default: None)" noise.
    """

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or default in (None, False, argparse.SUPPRESS)
                or action.option_strings == [] and action.nargs in ("?", "*")):
            return text
        return f"{text} (default: %(default)s)"


def common_parent() -> argparse.ArgumentParser:
    """Flags every subcommand accepts: ``-q/--quiet`` and ``-v/--verbose``."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("output")
    g.add_argument("-q", "--quiet", action="store_true", help="print errors and warnings only")
    g.add_argument("-v", "--verbose", action="store_true", help="print debugging detail")
    return p


def add_command(subparsers, name, help, description, examples):
    """Create a subcommand parser with the shared flags, formatter and an examples epilog."""
    return subparsers.add_parser(
        name, help=help, description=description, parents=[common_parent()],
        formatter_class=_Formatter, epilog="examples:\n" + "\n".join(f"  {e}" for e in examples),
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="prt", formatter_class=_Formatter,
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


def _configure_logging(args) -> None:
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


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    _configure_logging(args)
    try:
        code = args.func(args)
    except PrtError as exc:
        print(f"prt: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        # a file system failure the library did not anticipate (a read-only or missing
        # folder, a full disk): name the file, no traceback
        name = exc.filename2 or exc.filename
        what = f"{name}: " if name else ""
        print(f"prt: error: {what}{exc.strerror or exc} (is the folder writable, is the disk "
              f"full?)", file=sys.stderr)
        return 1
    except MemoryError:
        # numpy's _ArrayMemoryError is a MemoryError: an absurd size or sample count
        print("prt: error: out of memory; reduce the image size, samples, order or mesh "
              "resolution", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("prt: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)

