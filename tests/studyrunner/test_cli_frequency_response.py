"""Tests of ``studyrunner frequency-response`` (studyrunner/cli/frequency_response.py).

The command is run through ``studyrunner.cli.main.main`` (argument parsing, error
mapping to one stderr line and exit code 2; stderr also carries the plain progress line,
stderr being no terminal here), plus one smoke test of the real entry point.
"""
from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest
from cli_output import error_lines

from controller.design_study import effort_response
from studyrunner.cli import main as cli_main

FILES = ["fig2b_effort_response.csv", "fig2b_effort_response.png", "fig2b_effort_response.pdf"]


@pytest.fixture
def run_cli():
    return cli_main.main



def test_writes_the_three_files_and_prints_their_paths(run_cli, tmp_path, capsys):
    out = tmp_path / "fig"
    code = run_cli(["frequency-response", "--out", str(out), "--alpha", "0.5"])
    captured = capsys.readouterr()
    assert code == 0
    assert captured.out.splitlines() == [str(out / name) for name in FILES]
    assert error_lines(captured.err) == []
    table = pd.read_csv(out / FILES[0])
    pd.testing.assert_frame_equal(table, effort_response(alpha=0.5), rtol=1e-8)


def test_model_parameters_reach_the_table(run_cli, tmp_path, capsys):
    out = tmp_path / "fig"
    args = ["--k", "3.0", "--b", "0.05", "--kp", "20", "--muscle-rise-s", "0.1", "--actuator-cutoff-hz", "1.0"]
    assert run_cli(["frequency-response", "--out", str(out), *args]) == 0
    expected = effort_response(k=3.0, b=0.05, kp=20.0, muscle_rise_s=0.1, actuator_cutoff_hz=1.0)
    pd.testing.assert_frame_equal(pd.read_csv(out / FILES[0]), expected, rtol=1e-8)


def test_bad_alpha_is_one_stderr_line_and_exit_2(run_cli, tmp_path, capsys):
    out = tmp_path / "fig"
    code = run_cli(["frequency-response", "--out", str(out), "--alpha", "1.5"])
    captured = capsys.readouterr()
    assert code == 2
    assert error_lines(captured.err) == [
        "studyrunner frequency-response: error: effort_response alpha: must lie in (0, 1], got 1.5"
    ]
    assert not out.exists()


def test_unwritable_output_is_one_stderr_line_and_exit_2(run_cli, tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code = run_cli(["frequency-response", "--out", str(blocker / "fig")])
    captured = capsys.readouterr()
    assert code == 2
    assert error_lines(captured.err) == [
        f"studyrunner frequency-response: error: {blocker / 'fig'}: cannot be written: {blocker} is a file, not a folder"]


def test_an_earlier_figure_is_replaced_only_with_force(run_cli, tmp_path, capsys):
    out = tmp_path / "fig"
    out.mkdir()
    (out / FILES[0]).write_text("mine\n")
    assert run_cli(["frequency-response", "--out", str(out)]) == 2
    assert error_lines(capsys.readouterr().err) == [
        f"studyrunner frequency-response: error: {out}: refused: would replace {FILES[0]} there; "
        "choose another place or pass --force"]
    assert (out / FILES[0]).read_text() == "mine\n"
    assert run_cli(["frequency-response", "--out", str(out), "--force"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(out / FILES[0]), effort_response(), rtol=1e-8)


def test_a_write_failing_half_way_leaves_no_file_of_the_figure(run_cli, tmp_path, capsys, monkeypatch):
    import analysis.figures as figures

    def full_disk(*args, **kwargs):  # after the CSV: the PNG finds the disk full
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(figures, "_save_png_pdf", full_disk)
    out = tmp_path / "fig"
    out.mkdir()
    (out / "unrelated.txt").write_text("x")
    assert run_cli(["frequency-response", "--out", str(out)]) == 2
    assert error_lines(capsys.readouterr().err) == [
        f"studyrunner frequency-response: error: cannot write the design study into {out}: "
        "[Errno 28] No space left on device"]
    assert sorted(p.name for p in out.iterdir()) == ["unrelated.txt"]  # the CSV written before is taken away


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_installed_entry_point_smoke(tmp_path):
    out = tmp_path / "fig"
    result = subprocess.run(
        [sys.executable, "-m", "studyrunner", "frequency-response", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
