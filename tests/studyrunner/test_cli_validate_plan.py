"""Tests of the ``validate`` and ``plan`` commands through studyrunner.cli.main.main.

Malformed fixtures are shared with tests/data_schema/test_protocol_io.py (see
its docstring for their ``# expect:`` header and ``#<`` line marker).
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from studyrunner.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = sorted((ROOT / "protocols").glob("*.yaml"))
STUDY2 = ROOT / "protocols" / "study2_assistance.yaml"
MALFORMED = sorted((ROOT / "tests" / "data_schema" / "malformed").glob("*.yaml"))
ISSUE_LINE = re.compile(r"^(?P<file>.+?):(?P<line>\d+):(?P<col>\d+): (?P<path>\S+): (?P<message>.+)$")


def expected_location(path: Path) -> tuple[str, int]:
    lines = path.read_text(encoding="utf-8").splitlines()
    field = lines[0].removeprefix("# expect:").split("|", 1)[0].strip()
    marked = [n for n, text in enumerate(lines, start=1) if "#<" in text and n > 1]
    return field, marked[0] if marked else 1


def test_validate_shipped_protocols_ok(capsys):
    assert main(["validate", *map(str, PROTOCOLS)]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines() == [f"{p}: ok" for p in PROTOCOLS]
    assert err == ""


@pytest.mark.parametrize("path", MALFORMED, ids=[p.stem for p in MALFORMED])
def test_validate_reports_each_problem_as_file_line_col_field_message(path, capsys):
    assert main(["validate", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert lines
    parsed = [ISSUE_LINE.match(line) for line in lines]
    assert all(parsed), lines
    assert {m["file"] for m in parsed} == {str(path)}
    field, line = expected_location(path)
    assert (field, line) in {(m["path"], int(m["line"])) for m in parsed}


def test_validate_checks_every_file_and_fails_if_any_is_bad(capsys):
    bad = MALFORMED[0]
    assert main(["validate", str(PROTOCOLS[0]), str(bad), str(PROTOCOLS[1])]) == 2
    out, err = capsys.readouterr()
    assert out.splitlines() == [f"{PROTOCOLS[0]}: ok", f"{PROTOCOLS[1]}: ok"]
    assert err.startswith(f"{bad}:")


def test_validate_missing_file(tmp_path, capsys):
    missing = tmp_path / "nope.yaml"
    assert main(["validate", str(missing)]) == 2
    assert capsys.readouterr().err == f"{missing}:1:1: <root>: file not found\n"


def test_plan_study2_table_is_complete_and_repeatable(capsys):
    assert main(["plan", str(STUDY2), "--participant", "P01"]) == 0
    first = capsys.readouterr().out
    assert main(["plan", str(STUDY2), "--participant", "P01"]) == 0
    assert capsys.readouterr().out == first
    rows = [line.split() for line in first.splitlines() if re.match(r"^\s*\d+  \S", line)]
    assert [int(r[0]) for r in rows] == list(range(1, len(rows) + 1))
    tracking = [r for r in rows if r[2] == "assisted_tracking"]
    by_speed: dict[str, list[str]] = {}
    for r in tracking:
        by_speed.setdefault(r[4], []).append(r[3])
    assert list(by_speed) == ["8dps", "40dps", "80dps", "120dps"]
    assert all(conds[:3] == ["none"] * 3 for conds in by_speed.values())
    assert by_speed["8dps"][-3:] == ["dynamic_nolpv"] * 3
    reaching = [r for r in rows if r[2] == "target_reaching"]
    assert len(reaching) == 9 and all(r[8] == "15:" and len(r[9:]) == 15 for r in reaching)
    assert re.search(r"total planned time \d+\.\d s", first)
    assert re.search(r"^seed \d+$", first, re.M)


def test_plan_differs_between_participants(capsys):
    outputs = []
    for pid in ("P01", "P02", "P03", "P04"):
        assert main(["plan", str(STUDY2), "--participant", pid, "--json"]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    orders = {tuple(t["condition"] for t in doc["trials"] if t["kind"] == "assisted_tracking") for doc in outputs}
    assert len(orders) > 1
    assert len({doc["seed"] for doc in outputs}) == 4


def test_plan_json_document(capsys):
    assert main(["plan", str(STUDY2), "--participant", "P07", "--enrolment", "3", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["participant_id"] == "P07" and document["enrolment"] == 3
    assert isinstance(document["seed"], int)
    assert document["n_trials"] == len(document["trials"])
    total = sum(t["planned_duration_s"] + t["details"].get("rest_after_s", 0) for t in document["trials"])
    assert document["total_duration_s"] == pytest.approx(total)


@pytest.mark.parametrize(("name", "method", "words"), [
    ("study2_assistance", "swap", "the paper's swapped Everett surface"),
    ("study1_model_comparison", "swap", "the paper's swapped Everett surface"),
    ("demo", "exact", "numerical inverse of the forward Everett map"),
])
def test_plan_shows_the_s3_inverse_method(capsys, name, method, words):
    path = ROOT / "protocols" / f"{name}.yaml"
    assert main(["plan", str(path), "--participant", "P01"]) == 0
    assert f"\nS3 inverse {method} ({words}, Section III-C)\n" in capsys.readouterr().out
    assert main(["plan", str(path), "--participant", "P01", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["s3_inverse"] == method


def test_plan_of_a_bad_protocol_reports_located_issues(capsys):
    bad = MALFORMED[-1]
    assert main(["plan", str(bad), "--participant", "P01"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err
    assert all(ISSUE_LINE.match(line) for line in err.splitlines())


def test_plan_error_is_one_line(tmp_path, capsys):
    path = tmp_path / "latin.yaml"
    path.write_text("""\
study_id: t
version: "1"
blocks:
  - id: reach
    kind: target_reaching
    targets_deg: [-10, 10]
    conditions: [none]
    target_order: {mode: latin_square}
""")
    assert main(["plan", str(path), "--participant", "alice"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.splitlines()) == 1 and err.startswith("studyrunner plan: error: ") and "enrolment" in err


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_installed_entry_point_smoke(tmp_path):
    exe = shutil.which("studyrunner")
    assert exe, "the studyrunner entry point is not installed (pip install -e .)"
    good = subprocess.run([exe, "validate", *map(str, PROTOCOLS)], capture_output=True, text=True, timeout=120)
    assert good.returncode == 0, good.stderr
    assert good.stdout.count(": ok") == len(PROTOCOLS)
    bad = subprocess.run([exe, "validate", str(MALFORMED[0])], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and bad.stderr.startswith(f"{MALFORMED[0]}:")
