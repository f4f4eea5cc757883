"""``stabfit`` command line.

Each sub-command lives in its own ``stabfit/_cmd_*.py`` module exposing
``register(subparsers)`` (found by name, so adding a command touches no other file); the
handler it sets with ``set_defaults(handler=...)`` returns an exit code. Expected failures
(bad input, an existing output) are reported as one line on stderr with exit code 2, never
as a traceback.
"""

import argparse
import errno
import importlib
import logging
import pkgutil
import sys

import stabfit


def _expected_errors():
    # every package's InputError is one of these: nothing is imported to name them
    from stabfit_common import InputError, OutputExists

    return (InputError, OutputExists, OSError)


def _version():
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("stabfit")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _Version(argparse.Action):
    """``--version``, looked up only when asked (importlib.metadata costs 30 ms)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"stabfit {_version()}")  # on stdout, as argparse's own version action
        parser.exit(0)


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
    parser.add_argument(
        "--version", action=_Version, nargs=0, help="print the stabfit version and exit"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(stabfit.__path__), key=lambda m: m.name):
        if info.name.startswith("_cmd_"):
            importlib.import_module(f"stabfit.{info.name}").register(sub)
    return parser


#: errno of a write that found no room (no space, over quota, file too large)
_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def main(argv=None):
    """Entry point of the ``stabfit`` console script; returns the exit code."""
    from stabfit import _interrupt

    # called as the console script (argv None) the process exits next: keep the handlers,
    # so a signal after the work is done cannot turn its exit code into a kill
    with _interrupt.installed(restore=argv is not None):
        code = _main(argv, _interrupt)
    if argv is None and _interrupt.requested() is not None:
        _interrupt.leave(code)  # does not return
    return code


def _main(argv, _interrupt):
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, a usage error: already said, and done
        return exc.code if isinstance(exc.code, int) else 2
    except KeyboardInterrupt as exc:
        _interrupt.finishing()
        print("stabfit: interrupted; nothing was written", file=sys.stderr)
        return _interrupt.exit_code(exc)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        code = int(args.handler(args) or 0)
        _interrupt.finishing()
        return code
    except KeyboardInterrupt as exc:
        return _interrupted(args, exc, _interrupt)
    except _expected_errors() as exc:
        if _interrupt.is_interrupt(exc):
            return _interrupted(args, exc, _interrupt)
        _interrupt.finishing()
        message = str(exc)
        if isinstance(exc, OSError) and exc.filename is not None:
            message = f"{exc.filename}: {exc.strerror}"
        elif isinstance(exc, OSError) and exc.errno in _FULL:
            # a write that ran out of room names no file: the command's output is where
            out = getattr(args, "out", None) or getattr(args, "outdir", None)
            where = f"{out}: " if out else ""
            message = f"{where}{exc.strerror} while writing; free space there or write elsewhere"
        print(f"stabfit {args.command}: error: {message}", file=sys.stderr)
        return 2
    except Exception as exc:
        # a signal inside an import or a library's own machinery can surface as another
        # error (RuntimeError from a class body cut short): still an interruption
        if _interrupt.is_interrupt(exc):
            return _interrupted(args, exc, _interrupt)
        raise


def _interrupted(args, exc, _interrupt):
    import signal

    _interrupt.finishing()  # a second Ctrl-C does not cut the message short
    what = "nothing was written"
    if args.command == "batch":
        what = "finished runs are kept and listed in summary.csv; rerun to do the rest"
    name = str(exc) if isinstance(exc, KeyboardInterrupt) and str(exc) else None
    if name is None:
        signum = _interrupt.requested()
        name = signal.Signals(signum).name if signum else "SIGINT"
    print(f"stabfit {args.command}: interrupted ({name}); {what}", file=sys.stderr)
    return _interrupt.exit_code(exc)
