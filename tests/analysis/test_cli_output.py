"""What the command line prints into a pipe or a file (issue 15): progress as plain lines on
stderr, results on stdout, nothing re-wrapped to a terminal's width."""
from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fixtures import build_study2

from studyrunner.cli._console import OperatorConsole, StepProgress

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "studyrunner.cli.main"]
NARROW = {**os.environ, "COLUMNS": "40"}


@pytest.mark.slow  # a whole analysis in a fresh process, about ten seconds: CI runs it (-m slow)
def test_analyze_into_a_pipe_prints_progress_lines_on_stderr(tmp_path):
    data = tmp_path / "data"
    build_study2(data, participants=("01", "02", "03"), speeds_dps=(8.0,), trials_per_condition=1,
                 calibration_s=8.0, reaching_hold_s=0.8)
    done = subprocess.run([*CLI, "analyze", str(data), "--out", str(tmp_path / "out"), "--figure-formats", "none"],
                          capture_output=True,
                          text=True, env=NARROW, check=False, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    progress = done.stderr.splitlines()
    assert progress[0].startswith("analyze: sessions: searching (")
    assert any(line.startswith("analyze: metrics 1/") for line in progress)
    assert progress[-1].startswith("analyze: report (")
    assert all(line.startswith("analyze: ") and line.endswith(" s)") for line in progress)
    assert "\r" not in done.stderr and "\x1b" not in done.stderr  # no terminal control in a pipe
    assert f"report: {tmp_path / 'out' / 'report.md'}" in done.stdout


def test_plan_into_a_file_keeps_full_width_rows(tmp_path):
    out = tmp_path / "plan.txt"
    with out.open("w") as stream:
        subprocess.run([*CLI, "plan", "protocols/study2_assistance.yaml", "--participant", "P01"], stdout=stream,
                       env=NARROW, check=True, cwd=ROOT)
    lines = out.read_text().splitlines()
    header = next(line for line in lines if line.split()[:2] == ["#", "block"])
    assert len(header) > 40
    rows = lines[lines.index(header) + 2:lines.index("", lines.index(header))]
    assert len(rows) > 10
    assert [int(row.split()[0]) for row in rows] == list(range(1, len(rows) + 1))  # one line per trial
    assert all(len(row.split()) >= 8 for row in rows)


def test_console_messages_into_a_pipe_are_never_wrapped(monkeypatch):
    stream = io.StringIO()
    monkeypatch.setattr(sys, "stdout", stream)
    monkeypatch.setenv("COLUMNS", "40")
    console = OperatorConsole(assume_yes=True)
    long = "session complete: 42/42 trials in " + "/very/long/path" * 12
    console.message(long)
    console.close()
    assert stream.getvalue() == long + "\n"


def test_step_progress_on_a_pipe_is_one_plain_line_per_step():
    stream = io.StringIO()
    with StepProgress("fit", stream=stream) as progress:
        progress("reading kin.tsv")
        progress("identifying S1/D1 (1 of 3)")
    lines = stream.getvalue().splitlines()
    assert [line.split(" (")[0] for line in lines] == ["fit: reading kin.tsv", "fit: identifying S1/D1"]
    assert all(line.endswith(" s)") for line in lines)
