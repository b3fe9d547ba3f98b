"""The results ``analyze`` writes are those of the golden folder, to the last digit.

``golden_tables/`` was written by ``make_golden_tables.py`` (its docstring says by which commit and
when it may be regenerated) from a small fixed data set. Both ways of running are compared with it:
in this process (``jobs=1``, where every figure's artists are also compared, through the signature
recorded when it is saved) and over two worker processes (``jobs=2``, where the order of the rows,
figures and notes must not depend on which worker finishes first; ``-m slow``, as it doubles the time).
"""
from __future__ import annotations

import json

import pytest
from make_golden_tables import GOLDEN, build_golden_dataset, normalised_report, run_golden_analysis

GOLDEN_FIGURES = json.loads((GOLDEN / "figures.json").read_text(encoding="utf-8"))
TABLE_NAMES = sorted(p.name for p in (GOLDEN / "tables").iterdir())


@pytest.fixture(scope="module")
def golden_data(tmp_path_factory):
    return build_golden_dataset(tmp_path_factory.mktemp("golden_data"))


_RUNS: dict[int, tuple] = {}


def _run(jobs: int, golden_data, tmp_path_factory) -> tuple:
    """``(results folder, what make_golden_tables records)`` of one analysis, made once per module."""
    if jobs not in _RUNS:
        out = tmp_path_factory.mktemp(f"golden_out_{jobs}")
        _RUNS[jobs] = out, run_golden_analysis(golden_data, out, jobs=jobs)
    return _RUNS[jobs]


@pytest.fixture(scope="module", params=[1, pytest.param(2, marks=pytest.mark.slow)], ids=["in_process", "two_workers"])
def analysed(request, golden_data, tmp_path_factory):
    return _run(request.param, golden_data, tmp_path_factory)


@pytest.fixture(scope="module")
def in_process(golden_data, tmp_path_factory):
    return _run(1, golden_data, tmp_path_factory)


def test_the_golden_folder_holds_every_table():
    assert TABLE_NAMES == ["condition_summary.csv", "replication.csv", "study1_paired_tests.csv",
                           "study2_contrasts.csv", "study2_models.csv", "study2_normalised_participants.csv",
                           "study2_normalised_summary.csv", "summary.md", "summary.tex", "trial_metrics.csv"]


@pytest.mark.parametrize("name", TABLE_NAMES)
def test_table_bytes_are_unchanged(analysed, name):
    out, _ = analysed
    assert (out / "tables" / name).read_bytes() == (GOLDEN / "tables" / name).read_bytes()


def test_no_table_is_added(analysed):
    out, _ = analysed
    assert sorted(p.name for p in (out / "tables").iterdir()) == TABLE_NAMES


def test_report_is_unchanged(analysed, golden_data):
    out, _ = analysed
    report = normalised_report((out / "report.md").read_text(encoding="utf-8"), golden_data)
    assert report == (GOLDEN / "report.md").read_text(encoding="utf-8")


def test_the_same_figure_files_are_written_in_the_same_order(analysed):
    _, figures = analysed
    assert figures["files"] == GOLDEN_FIGURES["files"]
    assert figures["result_order"] == GOLDEN_FIGURES["result_order"]


def test_every_figure_draws_the_same_numbers(analysed):
    _, figures = analysed
    changed = [name for name, digest in GOLDEN_FIGURES["csv_sha256"].items()
               if figures["csv_sha256"].get(name) != digest]
    assert changed == []


def test_every_figure_has_the_same_artists(in_process):
    """Texts and the data of every line, bar, collection and image (recorded in this process only)."""
    _, figures = in_process
    signatures = json.loads(json.dumps(figures["signatures"]))
    assert sorted(signatures) == sorted(GOLDEN_FIGURES["signatures"])
    changed = [stem for stem, signature in GOLDEN_FIGURES["signatures"].items() if signatures[stem] != signature]
    assert changed == []
