"""``stabfit`` command line.

Each sub-command lives in its own ``stabfit/_cmd_*.py`` module exposing
``register(subparsers)`` (found by name, so adding a command touches no other file); the
handler it sets with ``set_defaults(handler=...)`` returns an exit code. Expected failures
(bad input, an existing output) are reported as one line on stderr with exit code 2, never
as a traceback.
"""

import argparse
import importlib
import logging
import pkgutil
import sys

import stabfit


def _expected_errors():
    import fitting
    from stabfit._checks import InputError
    from stabfit._io import OutputExists

    errors = [fitting.InputError, InputError, OutputExists, OSError]
    for package in ("tracking", "synth"):
        module = importlib.import_module(package)
        if hasattr(module, "InputError"):
            errors.append(module.InputError)
    return tuple(errors)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (``--help`` shows the usage)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    """Return the argument parser with every sub-command registered."""
    parser = _Parser(
        prog="stabfit",
        description="Stability coefficients and their diagnosis from wind-tunnel film.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(stabfit.__path__), key=lambda m: m.name):
        if info.name.startswith("_cmd_"):
            importlib.import_module(f"stabfit.{info.name}").register(sub)
    return parser


def main(argv=None):
    """Entry point of the ``stabfit`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.handler(args) or 0)
    except _expected_errors() as exc:
        message = str(exc)
        if isinstance(exc, OSError) and exc.filename is not None:
            message = f"{exc.filename}: {exc.strerror}"
        print(f"stabfit {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        what = "finished runs are kept" if args.command == "batch" else "nothing was written"
        print(f"stabfit {args.command}: interrupted; {what}", file=sys.stderr)
        return 130
