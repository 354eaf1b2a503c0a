"""The `latpanel` command: argument parsing and the one place where errors become exit statuses.

Subcommand groups live in cli_<group>.py, each with register(subparsers). Heavy modules (numpy,
OpenCV) are imported inside the handlers, so `latpanel --help` and quick commands start fast.
"""
from __future__ import annotations

import argparse
import sys

from . import __version__
from .errors import RuntimeFailure, UserError


class UsageError(UserError):
    """A command line argparse refuses: one line naming the help to read; `usage` is printed
    instead when a command group was given no command (bare `latpanel`, `latpanel layout`)."""

    def __init__(self, message: str, usage: str | None = None) -> None:
        super().__init__(message)
        self.usage = usage


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors are one line and exit 2 like every other bad input."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        if message.endswith("required: COMMAND"):
            raise UsageError(message, usage=self.format_help())
        raise UsageError(f"{message} (see {self.prog} --help)")


def _unrecognized(args, extras: list[str]) -> UsageError:
    """Arguments no option took. Several existing files after a SOURCE are a glob the shell expanded:
    say to quote it, since latpanel reads an image sequence from the glob itself."""
    import os

    message = f"unrecognized arguments: {' '.join(extras)}"
    command = " ".join(c for c in ("latpanel", args.group, getattr(args, "command", None)) if c)
    if args.group == "stream" and any(os.path.exists(e) for e in extras):
        message += ("; several files after SOURCE look like a glob the shell expanded: quote it, e.g. "
                    "'frames/*.png', so latpanel reads the image sequence itself")
    return UsageError(f"{message} (see {command} --help)")


def build_parser() -> argparse.ArgumentParser:
    from . import cli_flash, cli_info, cli_lattice, cli_layout, cli_sim, cli_stream

    parser = _Parser(prog="latpanel", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.description = "Design, build and drive LED panels on rank-1 lattices."
    parser.add_argument("--version", action="version", version=f"latpanel {__version__}")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND", parser_class=_Parser)
    groups.required = True
    cli_lattice.register(groups)
    cli_layout.register(groups)
    cli_info.register(groups)
    cli_sim.register(groups)
    cli_stream.register(groups)
    cli_flash.register(groups)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args, extras = build_parser().parse_known_args(argv)
        if extras:
            raise _unrecognized(args, extras)
        return int(args.handler(args) or 0)
    except UsageError as exc:
        print(exc.usage if exc.usage else f"latpanel: error: {exc}", file=sys.stderr, end="" if exc.usage else "\n")
        return exc.exit_status
    except UserError as exc:
        print(f"latpanel: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except RuntimeFailure as exc:
        print(f"latpanel: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("latpanel: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
