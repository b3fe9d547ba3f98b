"""The command line starts without its heavy dependencies (issue 15, "fast start").

Timing is the benchmark's job (benchmarks/bench_startup.py); here the cause is checked: which
modules a fresh interpreter has loaded after building the parser for each command.
"""
from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys

import pytest

from studyrunner.cli._registry import COMMANDS
from studyrunner.cli.main import build_parser, main

HEAVY = ("numpy", "scipy", "pandas", "matplotlib", "pydantic", "statsmodels", "rich", "yaml")


def _loaded_after(code: str) -> list[str]:
    probe = f"{code}\nimport sys, json\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return [m for m in json.loads(out.stdout.splitlines()[-1]) if m in HEAVY]


def test_top_level_help_imports_no_command_module_and_nothing_heavy():
    assert _loaded_after("from studyrunner.cli.main import build_parser; build_parser(['--help'])") == []


def test_each_command_parser_is_built_without_heavy_imports():
    """One interpreter builds each command's parser in turn and notes the first that loads a heavy
    module (the modules loaded before stay loaded, so the first one to appear is the culprit)."""
    code = "\n".join([
        "import json, sys",
        "from studyrunner.cli.main import build_parser",
        f"heavy, names, seen = {HEAVY!r}, {[c.name for c in COMMANDS]!r}, {{}}",
        "for name in names:",
        "    build_parser([name])",
        "    new = sorted({m.split('.')[0] for m in sys.modules} & set(heavy) - set().union(*seen.values()))",
        "    if new:",
        "        seen[name] = new",
        "print(json.dumps(seen))",
    ])
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.splitlines()[-1]) == {}


def test_every_registered_command_has_a_module_with_arguments_and_run():
    for command in COMMANDS:
        module = importlib.import_module(f"studyrunner.cli.{command.module}")
        assert callable(module.add_arguments), command.name
        assert callable(module.run), command.name


def test_help_lists_commands_in_workflow_order_with_examples_and_exit_codes(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["--help"])
    assert stopped.value.code == 0
    out = capsys.readouterr().out
    positions = [re.search(rf"^    {re.escape(c.name)}(\s|$)", out, re.M).start() for c in COMMANDS]
    assert positions == sorted(positions)
    for command in COMMANDS:
        assert command.example in out
    assert "exit codes:" in out
    for code in ("0", "2", "3", "130"):
        assert f"\n  {code:>3}  " in out


def test_version_goes_to_stdout(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("studyrunner ")


@pytest.mark.parametrize("shell", ["bash", "zsh"])
def test_completion_script_names_every_command(shell, capsys):
    assert main(["completion", shell]) == 0
    script = capsys.readouterr().out
    for command in COMMANDS:
        assert command.name in script
    assert "--participant" in script  # options of the commands too, not only their names


def test_completion_script_is_valid_bash(tmp_path, capsys):
    assert main(["completion", "bash"]) == 0
    script = tmp_path / "studyrunner.bash"
    script.write_text(capsys.readouterr().out)
    checked = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True, check=False)
    assert checked.returncode == 0, checked.stderr


def test_every_parser_builds_together():
    parser = build_parser([], every_command=True)
    args = parser.parse_args(["plan", "x.yaml", "--participant", "P01"])
    assert args.participant == "P01"


@pytest.mark.parametrize(("argv", "needle"), [
    (["plan"], "the following arguments are required: FILE, --participant"),
    (["validate", "p.yaml", "--no-such-option"], "unrecognized arguments: --no-such-option"),
    (["nosuch"], "invalid choice: 'nosuch'"),
    (["--bogus", "validate", "p.yaml"], "unrecognized arguments: --bogus"),
    (["analyze", "data", "--out", "r", "--jobs", "two"], "argument --jobs: invalid int value: 'two'"),
])
def test_a_usage_mistake_is_one_line_on_stderr_with_exit_code_2(argv, needle, capsys):
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    command = "studyrunner" if argv[0] in ("nosuch", "--bogus") else f"studyrunner {argv[0]}"
    assert lines[0].startswith(f"{command}: error: ") and needle in lines[0]
    assert lines[0].endswith(f"(usage: {command} --help)")
