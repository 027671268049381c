"""The ``pdsc`` command.

Each subcommand lives in its own module of this package and defines
``register(subparsers)``, which adds its parser and sets ``func`` to the
function that runs it; modules are discovered, so adding a command means adding
a file. Modules whose names start with ``_`` hold shared helpers, not commands.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import pkgutil
import sys
import warnings

import pdsc

from pdsc.errors import PdscError, advice_for

__all__ = ["build_parser", "main", "entry_point"]


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are two lines: the error, and where the help is.

    argparse's own prints the whole usage first, 20 lines for ``pdsc study``, above
    the one line that matters.
    """

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n(all options: {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pdsc", description="Position domain synchronization control (Ouyang & Pano 2014) on Pinocchio.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {pdsc.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        module.register(sub)
    return parser


def _warning_line(message, category, filename, lineno, line=None):
    # A user of the command wants the warning, not the source line that raised it.
    return f"pdsc: warning: {message}\n"


def main(argv=None) -> int:
    """Run one ``pdsc`` command; bad input ends with one ``pdsc COMMAND: error: ...`` line and status 2.

    Options are checked by their argparse types (:mod:`pdsc.cli._args`) before the
    command starts; errors the command finds later are :class:`~pdsc.errors.PdscError`
    (and file-system errors, :class:`OSError`), printed without a traceback. A closed
    standard output (``| head``) ends a command with status 0 once its outputs are
    written (a command that writes files sets ``args.outputs_written`` when they are), else 2.
    """
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help, or a bad option (already reported): its status
        return exc.code if isinstance(exc.code, int) else 2
    formatwarning, warnings.formatwarning = warnings.formatwarning, _warning_line
    try:
        with advice_for("cli"):
            return int(args.func(args) or 0)
    except PdscError as exc:
        print(f"pdsc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # Output piped into e.g. `head`, which stopped reading: not an error of ours once
        # every output is written (a command that writes files says so in
        # args.outputs_written), else the command stopped short of them.
        _silence_stdout()
        if getattr(args, "outputs_written", True):
            return 0
        print(f"pdsc {args.command}: error: standard output was closed before every output was written "
              "(the command stopped; run it again without closing its output, e.g. > FILE)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pdsc {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        # A file that cannot be read or written (its name is in the message).
        print(f"pdsc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        warnings.formatwarning = formatwarning


def _silence_stdout():
    # What is left in stdout's buffer would raise again when Python flushes it at exit.
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


if __name__ == "__main__":
    sys.exit(main())


def entry_point() -> int:
    """The ``pdsc`` executable (and ``python -m pdsc``): :func:`main`, then a quick exit.

    At exit the interpreter's last garbage collections walk every object the command
    left (a study's figures, runs and arm), a noticeable part of a short command's wall time.
    The process ends right after, so they are left to the operating system to reclaim:
    frozen out of the collector (:func:`pdsc.util.compiled.leave_to_exit`, which also keeps
    nanobind from reporting the compiled objects in reference cycles as leaks). Every output
    is written and closed by then, and exit handlers still run. :func:`main` itself, called
    in-process (tests, scripts), frees as usual.
    """
    status = main()
    if "pdsc._native" in sys.modules:       # loaded by the command: its objects go with the process
        from pdsc.util.compiled import leave_to_exit
        leave_to_exit()
    else:
        gc.freeze()
    return status
