"""Tests of analysis/report.py: what ``report.md`` says for known inputs.

The sessions are real folders written by the fixtures and loaded by
``analysis.sessions.load_sessions``; tables, figures, notes and the
replication table are given directly, so every line of the report is known.
"""
from __future__ import annotations

import math
import os

import pandas as pd
import pytest
from fixtures import TrialSpec, calibration_kin, write_session

from analysis.report import TABLE_SENTENCES, figure_sentence, software_version, write_report
from analysis.sessions import Exclusion, load_sessions
from data_schema.session import PlannedTrial

STAMP = "20260105T100000"


def _session(root, pid: str, simulated: bool = False):
    planned = PlannedTrial(index=1, block_id="calib", kind="calibration", planned_duration_s=8.0)
    spec = TrialSpec(planned=planned, kin=calibration_kin(8.0), emg_rate_hz=None)
    return write_session(root, study_id="s", participant_id=pid, trials=[spec], emg=False, simulated=simulated)


@pytest.fixture
def sessions(tmp_path):
    _session(tmp_path / "data", "02")
    _session(tmp_path / "data", "01")
    _session(tmp_path / "data", "03", simulated=True)
    loaded, _ = load_sessions(tmp_path / "data", include_simulated=True)
    return loaded


def _report(tmp_path, sessions, **overrides) -> list[str]:
    out = tmp_path / "out"
    args = {
        "data_dir": tmp_path / "data", "sessions": sessions, "exclusions": [], "tables": {}, "figures": [],
        "notes": [], "metrics": pd.DataFrame(), "replication": None, "include_simulated": True, "mvc_sources": {},
    }
    path = write_report(out, **{**args, **overrides})
    assert path == out / "report.md"
    return path.read_text(encoding="utf-8").splitlines()


def _section(lines: list[str], title: str) -> list[str]:
    """The lines of one ``## title`` section, blank lines dropped."""
    start = lines.index(f"## {title}") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("## ")), len(lines))
    return [line for line in lines[start:end] if line]


def test_header_counts_sessions_simulated_ones_and_metric_rows(tmp_path, sessions):
    metrics = pd.DataFrame({"source": ["a", "b", "c", "d", "e"]})
    lines = _report(tmp_path, sessions, metrics=metrics)
    assert lines[0] == "# Analysis report"
    assert lines[2] == (
        f"Software: exosuit-studyrunner {software_version()} (analysis). Data: `{tmp_path / 'data'}`. "
        "3 session(s) analysed (1 simulated; simulated sessions included on request), 5 metric rows."
    )
    assert lines[4].startswith("Methods in brief: EMG band-pass 20-450 Hz")
    assert "the first 10% of every tracking trial is discarded" in lines[4]


def test_a_data_folder_named_in_another_encoding_is_written_with_backslash_escapes(tmp_path, sessions):
    odd = tmp_path / os.fsdecode(b"data\xff")  # not UTF-8: Python holds it as the surrogate \udcff
    lines = _report(tmp_path, sessions, data_dir=odd)  # read back as UTF-8: the file is valid UTF-8
    assert f"Data: `{tmp_path}/data\\udcff`." in lines[2]


def test_simulated_sessions_are_said_to_be_excluded_unless_asked(tmp_path, sessions):
    real = [s for s in sessions if not s.simulated]
    lines = _report(tmp_path, real, include_simulated=False)
    assert "2 session(s) analysed (0 simulated; simulated sessions excluded), 0 metric rows." in lines[2]


def test_tables_link_their_files_with_their_sentence(tmp_path, sessions):
    out = tmp_path / "out"
    tables = {"trial_metrics": out / "tables" / "trial_metrics.csv", "extra": out / "tables" / "extra.csv"}
    lines = _report(tmp_path, sessions, tables=tables)
    assert _section(lines, "Tables") == [
        f"- [tables/trial_metrics.csv](tables/trial_metrics.csv): {TABLE_SENTENCES['trial_metrics']}",
        "- [tables/extra.csv](tables/extra.csv): Table.",
    ]


def test_figures_link_png_pdf_and_data_and_group_the_calibration_figures(tmp_path, sessions):
    fig_dir = tmp_path / "out" / "figures"
    stems = ["fig5a_models_s", "calibration_s_sub-02_ses-1", "calibration_s_sub-01_ses-1"]
    figures = [fig_dir / f"{stem}.{suffix}" for stem in stems for suffix in ("csv", "png", "pdf")]
    lines = _report(tmp_path, sessions, figures=figures)
    assert _section(lines, "Figures") == [
        "- [figures/fig5a_models_s.png](figures/fig5a_models_s.png) ([pdf](figures/fig5a_models_s.pdf), "
        "[data](figures/fig5a_models_s.csv)): " + figure_sentence("fig5a_models_s"),
        "- Calibration loops u vs theta per participant and session, with the identified static maps when the "
        "models file loads (Fig. 4b): "
        "[sub-01 ses-1](figures/calibration_s_sub-01_ses-1.png) ([pdf](figures/calibration_s_sub-01_ses-1.pdf), "
        "[data](figures/calibration_s_sub-01_ses-1.csv)); "
        "[sub-02 ses-1](figures/calibration_s_sub-02_ses-1.png) ([pdf](figures/calibration_s_sub-02_ses-1.pdf), "
        "[data](figures/calibration_s_sub-02_ses-1.csv)).",
    ]


def test_no_figures_is_said(tmp_path, sessions):
    assert _section(_report(tmp_path, sessions), "Figures") == ["No figures were drawn."]


@pytest.mark.parametrize(
    ("stem", "sentence"),
    [
        ("fig2b_effort_response", "Frequency-domain design study of the static and dynamic controllers, Eq. 10 (Fig. 2b)."),
        ("s_example_tracking_triangle_8dps", "A representative participant at 8dps: position, reference, pressure, "
                                         "torque and EMG envelopes (Fig. 7 example)."),
        ("s_torque_emg_change_by_speed", "Change of interaction torque and per-muscle activation vs no control per "
                                         "speed: model estimate +- SE bars, each participant's own change joined "
                                         "across conditions (Fig. 7)."),
        ("calibration_s_sub-01_ses-20260105T100000", "Calibration loops (u vs theta) of sub-01, ses-20260105T100000 (Fig. 4b)."),
        ("something_else", "Figure."),
    ],
)
def test_figure_sentence(stem, sentence):
    assert figure_sentence(stem) == sentence


def test_sessions_table_has_one_sorted_row_per_session_with_its_counts(tmp_path, sessions):
    by_pid = {s.participant_id: s for s in sessions}
    metrics = pd.DataFrame({"source": [by_pid["01"].rel] * 3 + [by_pid["03"].rel]})
    mvc = {by_pid["01"].rel: "this session"}
    rows = _section(_report(tmp_path, sessions, metrics=metrics, mvc_sources=mvc), "Sessions included")
    assert rows[0] == "| study | participant | session | actuator | simulated | software | metric rows | MVC from |"
    version = by_pid["01"].manifest.software_version
    assert rows[2:] == [
        f"| s | 01 | ses-{STAMP} | small_pouch | False | {version} | 3 | this session |",
        f"| s | 02 | ses-{STAMP} | small_pouch | False | {version} | 0 |  |",
        f"| s | 03 | ses-{STAMP}sim | small_pouch | True | {version} | 1 |  |",
    ]


def test_exclusions_are_sorted_by_folder_and_notes_escape_table_pipes(tmp_path, sessions):
    exclusions = [Exclusion("trial", "s/sub-02/x", "kin.tsv missing"), Exclusion("session", "s/sub-01/y", "incomplete")]
    lines = _report(tmp_path, sessions, exclusions=exclusions, notes=["a | b", "two\nlines"])
    assert _section(lines, "Excluded, incomplete or partly analysed") == [
        "| what | folder | reason |",
        "|---|---|---|",
        "| session | s/sub-01/y | incomplete |",
        "| trial | s/sub-02/x | kin.tsv missing |",
    ]
    assert _section(lines, "Notes") == ["- a \\| b", "- two lines"]


def test_nothing_excluded_and_no_notes(tmp_path, sessions):
    lines = _report(tmp_path, sessions)
    assert _section(lines, "Excluded, incomplete or partly analysed") == ["Nothing was excluded."]
    assert "## Notes" not in lines
    assert "## Replication of the published results" not in lines


def test_replication_rows_give_three_significant_digits_and_blank_nan(tmp_path, sessions):
    replication = pd.DataFrame([{
        "study_id": "study2", "metric": "torque_mean_abs_nm", "trajectory": "reaching", "condition": "dynamic",
        "reference": "none", "quantity": "percent_change", "published": -70.0, "published_p": 5.04e-41,
        "this_study": -68.1234, "this_p": math.nan, "n_participants": 8, "agrees": True, "reproduced": "yes",
        "source": "Section V-B",
    }])
    rows = _section(_report(tmp_path, sessions, replication=replication), "Replication of the published results")
    assert rows[-1] == ("| study2 | torque_mean_abs_nm | reaching | dynamic | none | percent_change | -70 | 5.04e-41 "
                        "| -68.1 |  | 8 | True | yes | Section V-B |")
    assert rows[1] == "- **study2: 1 of 1 published findings reproduced**."
    assert len(rows) == 5  # the explanation, the verdict, the header, the rule, one row


def test_the_verdict_names_the_findings_not_reproduced(tmp_path, sessions):
    base = {"study_id": "study2", "metric": "torque_mean_abs_nm", "condition": "static", "reference": "none",
            "quantity": "percent_change", "published": -8.0, "published_p": 2.5e-4, "this_study": 8.0,
            "this_p": 0.01, "n_participants": 8, "agrees": "no", "source": "Section V-B"}
    replication = pd.DataFrame([{**base, "trajectory": "triangle_80dps", "reproduced": "no"},
                                {**base, "trajectory": "triangle_8dps", "reproduced": "yes"},
                                {**base, "trajectory": "reaching", "reproduced": ""},
                                {**base, "trajectory": "triangle_40dps", "condition": "", "reference": "",
                                 "quantity": "slope_per_trial", "reproduced": "no"}])
    rows = _section(_report(tmp_path, sessions, replication=replication), "Replication of the published results")
    assert rows[1] == ("- **study2: 1 of 3 published findings reproduced** (1 without an estimate here); "
                       "not reproduced: torque_mean_abs_nm triangle_80dps static vs none, "
                       "torque_mean_abs_nm triangle_40dps slope per trial.")


def test_the_same_inputs_give_the_same_bytes(tmp_path, sessions):
    assert _report(tmp_path, sessions, notes=["n"]) == _report(tmp_path, sessions, notes=["n"])
