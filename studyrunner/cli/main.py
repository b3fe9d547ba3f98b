"""Entry point of the ``studyrunner`` command: discovers command modules, maps errors."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

import studyrunner.cli as cli_pkg
from analysis.errors import AnalysisError
from controller.errors import ControllerError
from data_schema.errors import ProtocolError, SchemaError
from hardware.errors import HardwareError
from studyrunner import __version__
from studyrunner.errors import StudyRunnerError

USER_ERRORS = (SchemaError, ControllerError, HardwareError, StudyRunnerError, AnalysisError)
EXIT_USER_ERROR = 2


def _commands() -> list:
    modules = []
    for info in sorted(pkgutil.iter_modules(cli_pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_") or info.name in {"main", "common"}:
            continue
        module = importlib.import_module(f"{cli_pkg.__name__}.{info.name}")
        if hasattr(module, "NAME") and hasattr(module, "run"):
            modules.append(module)
    return modules


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="studyrunner",
        description="Run soft-exosuit user studies from YAML protocols, on the rig or a simulated participant.",
    )
    parser.add_argument("--version", action="version", version=f"studyrunner {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in _commands():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return EXIT_USER_ERROR
    try:
        return int(args._run(args) or 0)
    except ProtocolError as error:
        for issue in error.issues:
            print(str(issue), file=sys.stderr)
        return EXIT_USER_ERROR
    except USER_ERRORS as error:
        print(f"studyrunner {args.command}: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except BrokenPipeError:  # output piped into head & co: stop quietly
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"studyrunner {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
