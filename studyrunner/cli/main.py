"""Entry point of the ``studyrunner`` command: the parser from ``_registry``, errors mapped to exit codes.

Ctrl-C, SIGTERM and SIGHUP are handled from the first line of :func:`main`
(:class:`~studyrunner.interrupts.StopSignals`): the heavy imports (numpy,
pydantic, the command modules) happen inside it, so a Ctrl-C while the
program is still starting ends it with one line, not a traceback; once the
command runs, the first signal raises and the command closes down.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from studyrunner.errors import interrupt_behind
from studyrunner.interrupts import StopSignals, exit_code

EXIT_USER_ERROR = 2


def _epilog() -> str:
    from studyrunner.cli._registry import COMMANDS, EXIT_CODES

    width = max(len(c.name) for c in COMMANDS)
    lines = ["examples, in the order of a study:"]
    lines += [f"  {c.name:<{width}}  {c.example}" for c in COMMANDS]
    lines += ["", "exit codes:"]
    lines += [f"  {code:>3}  {meaning}" for code, meaning in EXIT_CODES]
    lines += ["", "studyrunner COMMAND --help describes one command."]
    return "\n".join(lines)


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked (importlib.metadata is slow)."""

    def __init__(self, option_strings, dest, **_):
        super().__init__(option_strings, dest, nargs=0, help="show the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from studyrunner import __version__

        print(f"studyrunner {__version__}")
        parser.exit()


def _invoked(argv: Sequence[str]) -> str | None:
    """The command named on the command line: its first word that is not an option."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def build_parser(argv: Sequence[str] | None = None, *, every_command: bool = False):
    """The parser; only the invoked command's module is imported (all of them with ``every_command``).

    The other commands are listed with their one-line help (from ``_registry``), so the top-level
    help and the error for a mistyped command are complete without importing them.
    """
    import importlib

    from studyrunner.cli._registry import COMMANDS

    parser = _Parser(
        prog="studyrunner",
        description="Run soft-exosuit user studies from YAML protocols, on the rig or a simulated participant.",
        epilog=_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands (in workflow order)")
    invoked = _invoked(sys.argv[1:] if argv is None else argv)
    for command in COMMANDS:
        p = sub.add_parser(command.name, help=command.help, description=f"{command.help}.",
                           epilog=f"example: {command.example}")
        if every_command or command.name == invoked:
            module = importlib.import_module(f"studyrunner.cli.{command.module}")
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    parser.commands = dict(sub.choices)
    return parser


class _Parser(argparse.ArgumentParser):
    """argparse with a usage mistake as one line on stderr (exit code 2), naming where the usage is.

    argparse prints the whole usage block first; a mistyped option among a session's commands
    should read like every other user error. The subcommands' parsers are of this class too
    (``add_subparsers`` makes its parsers with the parent's class).
    """

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003 - argparse's own signature
        super().__init__(*args, **kwargs)
        self.commands: dict[str, argparse.ArgumentParser] = {}
        """The command parsers by name (set on the top-level parser by :func:`build_parser`)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message} (usage: {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):  # noqa: ANN001 - argparse's own signature
        """As argparse's, but an unknown argument is reported by the command it was given to."""
        parsed, extra = self.parse_known_args(args, namespace)
        if extra:
            words = list(sys.argv[1:] if args is None else args)
            command = getattr(parsed, "command", None)
            where = self.commands.get(command or "", self)
            if command in words and any(w in words[:words.index(command)] for w in extra):
                where = self  # given before the command word: the top level's mistake
            where.error(f"unrecognized arguments: {' '.join(extra)}")
        return parsed


def user_errors() -> tuple[type[Exception], ...]:
    """The packages' error roots: one line on stderr and exit code 2."""
    from analysis.errors import AnalysisError
    from controller.errors import ControllerError
    from data_schema.errors import SchemaError
    from hardware.errors import HardwareError
    from studyrunner.errors import StudyRunnerError

    return SchemaError, ControllerError, HardwareError, StudyRunnerError, AnalysisError


def main(argv: Sequence[str] | None = None) -> int:
    with StopSignals(immediate=True) as stop:
        try:
            return _dispatch(argv, stop)
        except KeyboardInterrupt as error:  # outside a session (a session reports its own stop)
            what = "interrupted" if exit_code(error) == 130 else f"stopped by {error}"
            print(f"studyrunner: {what}", file=sys.stderr)
            return exit_code(error)


def _dispatch(argv: Sequence[str] | None, stop: StopSignals) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return EXIT_USER_ERROR
    stop.raise_from_now()
    try:
        return int(args._run(args) or 0)
    except BrokenPipeError:  # output piped into head & co: stop quietly
        sys.stderr.close()
        return 0
    except Exception as error:
        interrupt = interrupt_behind(error)  # a signal that broke an import (see interrupt_behind)
        if interrupt is not None:
            raise interrupt from None
        return _user_error(error, args.command)


def _user_error(error: Exception, command: str) -> int:
    """A package's error: one line on stderr (a protocol's: one per problem), exit code 2; others go on.

    The error classes are imported only here, when something went wrong: importing them loads
    their packages (pydantic, numpy), which a command like ``--help`` never needs.
    """
    from data_schema.errors import ProtocolError

    if isinstance(error, ProtocolError):
        for issue in error.issues:
            print(str(issue), file=sys.stderr)
        return EXIT_USER_ERROR
    if isinstance(error, user_errors()):
        print(f"studyrunner {command}: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    raise error


if __name__ == "__main__":
    sys.exit(main())
