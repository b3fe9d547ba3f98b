"""A wheel carries everything ``studyrunner demo`` needs (issue 15): built from this tree, installed
into a fresh virtual environment (its dependencies from the package index), run from a folder
outside the source tree."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _run(args: list[str], cwd: Path, timeout_s: float) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s, check=False)


@pytest.mark.slow  # builds a wheel and a virtual environment: a few minutes
@pytest.mark.long(140)
def test_wheel_in_a_fresh_venv_runs_the_demo_outside_the_source_tree(tmp_path):
    wheels, elsewhere = tmp_path / "wheels", tmp_path / "elsewhere"
    elsewhere.mkdir()
    built = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--wheel-dir", str(wheels), str(REPO)],
                 tmp_path, 600)
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = wheels.glob("exosuit_studyrunner-*.whl")
    venv = tmp_path / "venv"
    made = _run([sys.executable, "-m", "venv", str(venv)], tmp_path, 120)
    assert made.returncode == 0, made.stderr
    installed = _run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(wheel)], tmp_path, 900)
    assert installed.returncode == 0, installed.stderr[-2000:]
    where = _run([str(venv / "bin" / "python"), "-c", "import studyrunner; print(studyrunner.__file__)"],
                 elsewhere, 60)
    assert Path(where.stdout.strip()).is_relative_to(venv)  # the wheel's copy, not this checkout
    demo = _run([str(venv / "bin" / "studyrunner"), "demo", "--participants", "1", "--out", "out"], elsewhere, 900)
    assert demo.returncode == 0, demo.stderr[-3000:]
    assert (elsewhere / "out" / "results" / "report.md").is_file()
    sessions = list((elsewhere / "out" / "data").glob("*/sub-DEMO01/ses-*sim/session.json"))
    assert len(sessions) == 1
