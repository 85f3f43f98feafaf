"""The ``nurbsfit`` command line.

Each sub-command lives in ``nurbsfit.commands.<name>`` and exposes
``register(subparsers) -> argparse.ArgumentParser`` (which sets ``func``); the
modules import heavy dependencies lazily inside their ``run`` function.

Conventions for every command: ``-o/--output DIR``, ``--quiet``, ``--debug``,
``--seed``.  Exit codes: 0 success, 2 bad input (one line on stderr naming the file
and what to fix), 3 an invalid result (e.g. a solid that cannot be made valid),
1 a bug (traceback only with ``--debug``), 130 interrupted (Ctrl-C or SIGTERM: the work
stops at once, no partial file is left; an interrupted hybrid optimisation first writes
the best surface so far with ``"status": "interrupted"`` in ``summary.json``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

__all__ = ["main", "add_common_options", "COMMANDS"]

#: Sub-command modules (``nurbsfit.commands.<name>``) in display order.
COMMANDS = ["demo", "inspect", "parametrize", "surface", "patches", "segment", "solid", "convert"]


def add_common_options(parser: argparse.ArgumentParser, *, output: bool = True, seed: bool = True) -> None:
    """Add the options every command shares."""
    if output:
        parser.add_argument("-o", "--output", metavar="DIR", default=None,
                            help="folder for the results (created if missing)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars, only errors")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    if seed:
        parser.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="nurbsfit",
        description="Triangulated surfaces to NURBS surfaces and trivariate B-spline solids.",
    )
    parser.add_argument("--version", action="version", version=f"nurbsfit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"nurbsfit.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return (and exit with) its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args._flags = _dest_flags(parser, getattr(args, "command", None))
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return _exit(2, argv)
    debug = getattr(args, "debug", False)
    with warnings.catch_warnings():
        if getattr(args, "quiet", False):
            warnings.simplefilter("ignore")
        elif not debug:
            _one_line_warnings(args.command)
        return _exit(_run(args, debug), argv)


def _dest_flags(parser, command) -> dict:
    """``{dest: '--long-flag'}`` of a subcommand's options (library parameter -> CLI flag)."""
    sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
    cmd = sub.choices.get(command) if sub is not None and command else None
    out = {}
    for action in (cmd._actions if cmd is not None else ()):
        longs = [o for o in action.option_strings if o.startswith("--")]
        if longs:
            out[action.dest] = longs[0]
    return out


def _one_line_warnings(command):
    """Show the library's own warnings as one line each (``nurbsfit CMD: warning: ...``), no source line."""
    from .errors import NurbsfitWarning

    default = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, NurbsfitWarning):
            print(f"nurbsfit {command}: warning: {message}", file=sys.stderr if file is None else file)
        else:
            default(message, category, filename, lineno, file, line)

    warnings.showwarning = show


def _run(args, debug) -> int:
    from ._signals import sigterm_as_interrupt
    from .errors import NurbsfitError

    try:
        with sigterm_as_interrupt():
            try:
                code = args.func(args) or 0
            finally:
                for release in getattr(args, "_cleanup", ()):
                    release()
    except NurbsfitError as exc:
        if debug:
            raise
        msg = _flag_names(" ".join(str(exc).split("\n")), exc, args)
        print(f"nurbsfit {args.command}: error: {msg}", file=sys.stderr)
        code = getattr(exc, "exit_code", 2)
    except KeyboardInterrupt as exc:
        run = getattr(exc, "partial", None)
        written = getattr(run, "written", None)
        if written:
            print(f"nurbsfit {args.command}: interrupted; wrote the best result so far: "
                  f"{', '.join(str(w) for w in written)}", file=sys.stderr)
        else:
            print(f"nurbsfit {args.command}: interrupted; nothing written", file=sys.stderr)
        code = 130
    except Exception as exc:  # a bug
        if debug:
            raise
        print(f"nurbsfit {args.command}: internal error ({type(exc).__name__}: {exc}); "
              "this is a bug: please report it with the output of --debug", file=sys.stderr)
        code = 1
    return code


def _flag_names(msg: str, exc, args) -> str:
    """Rewrite the library parameter an error names (``exc.parameter``) into the command's flag."""
    import re

    name = getattr(exc, "parameter", None)
    flags = getattr(args, "_flags", {})
    flag = flags.get(name) if name else None
    if not flag:
        return msg
    return re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])", flag, msg)


def _exit(code: int, argv) -> int:
    if argv is None:  # called as a program
        if code == 130:  # interrupted: the outputs are written; skip the interpreter's slow teardown
            import os

            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
        sys.exit(code)
    return code


if __name__ == "__main__":  # pragma: no cover
    main()
