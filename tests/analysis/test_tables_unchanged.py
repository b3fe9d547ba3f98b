"""The results ``analyze`` writes are those of the golden folder, to the last digit.

``golden_tables/`` was written by ``make_golden_tables.py`` (its docstring says by which commit and
when it may be regenerated) from a small fixed data set. Both ways of running are compared with it:
in this process (``jobs=1``, where every figure's artists are also compared, through the signature
recorded when it is saved; the figures are not rendered, ``figure_formats=()``, which leaves their
content as it is and saves most of the time) and over two worker processes (``jobs=2``, every
format rendered, where the order of the rows, figures and notes must not depend on which worker
finishes first; ``-m slow``, as it doubles the time).
"""
from __future__ import annotations

import json
import re

import pytest
from make_golden_tables import GOLDEN, build_golden_dataset, normalised_report, run_golden_analysis

from analysis.figures import FIGURE_FORMATS

GOLDEN_FIGURES = json.loads((GOLDEN / "figures.json").read_text(encoding="utf-8"))
TABLE_NAMES = sorted(p.name for p in (GOLDEN / "tables").iterdir())


@pytest.fixture(scope="module")
def golden_data(tmp_path_factory):
    return build_golden_dataset(tmp_path_factory.mktemp("golden_data"))


_RUNS: dict[int, tuple] = {}


def _formats(jobs: int) -> tuple[str, ...]:
    return () if jobs == 1 else FIGURE_FORMATS


def _run(jobs: int, golden_data, tmp_path_factory) -> tuple:
    """``(results folder, what make_golden_tables records, formats)`` of one analysis, made once per module."""
    if jobs not in _RUNS:
        out = tmp_path_factory.mktemp(f"golden_out_{jobs}")
        _RUNS[jobs] = out, run_golden_analysis(golden_data, out, jobs=jobs, figure_formats=_formats(jobs)), \
            _formats(jobs)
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
    out, _, _ = analysed
    assert (out / "tables" / name).read_bytes() == (GOLDEN / "tables" / name).read_bytes()


def test_no_table_is_added(analysed):
    out, _, _ = analysed
    assert sorted(p.name for p in (out / "tables").iterdir()) == TABLE_NAMES


def _linked_to_data(report: str) -> str:
    """The golden report (every format rendered) as it reads when only the CSVs are written: each
    ``[label](f.png) ([pdf](f.pdf), [data](f.csv))`` becomes ``[label](f.csv)``, a label that was
    the PNG's path the CSV's."""
    def relink(match: re.Match) -> str:
        label, path = match.group(1), match.group(2)
        return f"[{path}.csv]({path}.csv)" if label == f"{path}.png" else f"[{label}]({path}.csv)"

    return re.sub(r"\[([^\]]*)\]\((figures/[^)]*)\.png\) \(\[pdf\]\(\2\.pdf\), \[data\]\(\2\.csv\)\)",
                  relink, report)


def test_report_is_unchanged(analysed, golden_data):
    out, _, formats = analysed
    report = normalised_report((out / "report.md").read_text(encoding="utf-8"), golden_data)
    golden = (GOLDEN / "report.md").read_text(encoding="utf-8")
    assert report == (golden if formats else _linked_to_data(golden))


def _rendered(names: list[str], formats: tuple[str, ...]) -> list[str]:
    """The golden file names (written with every format) that a run rendering ``formats`` writes."""
    return [n for n in names if n.rsplit(".", 1)[-1] in ("csv", *formats)]


def test_the_same_figure_files_are_written_in_the_same_order(analysed):
    _, figures, formats = analysed
    assert figures["files"] == _rendered(GOLDEN_FIGURES["files"], formats)
    assert figures["result_order"] == _rendered(GOLDEN_FIGURES["result_order"], formats)


def test_the_report_without_rendering_links_each_figure_to_its_data(in_process):
    out, _, _ = in_process
    report = (out / "report.md").read_text(encoding="utf-8")
    assert ".png" not in report and ".pdf" not in report
    for name in _rendered(GOLDEN_FIGURES["files"], ()):
        assert f"(figures/{name})" in report, name


def test_every_figure_draws_the_same_numbers(analysed):
    _, figures, _ = analysed
    changed = [name for name, digest in GOLDEN_FIGURES["csv_sha256"].items()
               if figures["csv_sha256"].get(name) != digest]
    assert changed == []


def test_every_figure_has_the_same_artists(in_process):
    """Texts and the data of every line, bar, collection and image (recorded in this process only)."""
    _, figures, _ = in_process
    signatures = json.loads(json.dumps(figures["signatures"]))
    assert sorted(signatures) == sorted(GOLDEN_FIGURES["signatures"])
    changed = [stem for stem, signature in GOLDEN_FIGURES["signatures"].items() if signatures[stem] != signature]
    assert changed == []
