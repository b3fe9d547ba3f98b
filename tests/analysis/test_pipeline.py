"""End to end: a small fixture study (both studies, a few participants) through ``analyze`` and the CLI."""
from __future__ import annotations

import json

import pandas as pd
import pytest
from fixtures import STUDY2_TORQUE, build_study1, build_study2, rewrite_json

from analysis.columns import STUDY1_COLUMNS, STUDY2_CONTRAST_COLUMNS, STUDY2_MODEL_COLUMNS
from analysis.errors import AnalysisError
from analysis.figures import check_figure_formats
from analysis.metrics import TABLE_COLUMNS
from analysis.pipeline import analyze
from analysis.published import REPLICATION_COLUMNS, load_published
from analysis.sessions import load_sessions
from studyrunner.cli.main import main

TABLES = ("trial_metrics.csv", "condition_summary.csv", "study1_paired_tests.csv", "study2_models.csv",
          "study2_contrasts.csv", "replication.csv", "summary.md", "summary.tex")
STUDY1 = "study1_model_comparison"
STUDY2 = "study2_assistance"


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    build_study1(root, participants=("01", "02", "03"), large_pouch=("01", "02"),
                 duration_s={0.1: 12.0, 1.0: 4.0, 2.0: 3.0}, calibration_s=8.0)
    folders = build_study2(root, participants=("01", "02", "03", "04"), speeds_dps=(8.0, 80.0),
                           trials_per_condition=2, calibration_s=8.0, reaching_hold_s=0.8)
    # participant 03: no MVC in session.json (taken from the MVC trials); participant 04: session aborted
    rewrite_json(folders[2] / "session.json", mvc_mv=None)
    rewrite_json(folders[3] / "session.json", status="aborted")
    # participant 01: one tracking trial truncated by a "crash" after it was hashed
    kin = next((folders[0] / "trials").glob("*_tracking_static_80dps")) / "kin.tsv"
    kin.write_bytes(kin.read_bytes()[:-300])
    build_study2(root, participants=("09",), speeds_dps=(8.0,), trials_per_condition=1, calibration_s=8.0,
                 reaching_hold_s=0.8, simulated=True)
    return root


@pytest.fixture(scope="module")
def result(data_dir, tmp_path_factory):
    messages = []
    out = tmp_path_factory.mktemp("results")
    res = analyze(data_dir, out, progress=messages.append, figure_formats=())  # CSVs: the content, not the pixels
    res.progress_messages = messages
    return res


def test_all_tables_are_written_with_their_columns(result):
    tables = result.out_dir / "tables"
    for name in TABLES:
        assert (tables / name).is_file(), name
    metrics = pd.read_csv(tables / "trial_metrics.csv")
    assert list(metrics.columns) == list(TABLE_COLUMNS)
    assert set(metrics["study"]) == {STUDY1, STUDY2}
    assert not metrics["simulated"].any()
    assert list(pd.read_csv(tables / "study1_paired_tests.csv").columns) == ["study", "simulated", "actuator", *STUDY1_COLUMNS]
    assert list(pd.read_csv(tables / "study2_models.csv").columns) == ["study", "simulated", "actuator", *STUDY2_MODEL_COLUMNS]
    assert list(pd.read_csv(tables / "study2_contrasts.csv").columns) == ["study", "simulated", "actuator", *STUDY2_CONTRAST_COLUMNS]
    assert list(pd.read_csv(tables / "replication.csv").columns) == list(REPLICATION_COLUMNS)
    # study 1: 3 participants x 18 + 2 large-pouch sessions x 2; study 2: 3 x (8 + 6 + 6) - 1 truncated
    assert (metrics["study"] == STUDY1).sum() == 3 * 18 + 2 * 2
    assert (metrics["study"] == STUDY2).sum() == 3 * 20 - 1
    assert set(metrics.loc[metrics["study"] == STUDY2, "participant"].astype(str).str.zfill(2)) == {"01", "02", "03"}


def test_metric_rows_are_sorted_and_metrics_apply_where_they_should(result):
    metrics = result.metrics
    keys = ["study", "participant", "session", "block", "trajectory", "condition", "trial"]
    assert metrics.equals(metrics.sort_values(keys + ["trial_index"], kind="mergesort").reset_index(drop=True))
    reaching = metrics["trajectory"] == "reaching"
    assert metrics.loc[reaching, "finish_time_s"].notna().all()
    assert metrics.loc[~reaching, "finish_time_s"].isna().all()
    assert metrics.loc[reaching, "nrmse"].isna().all()
    study1 = metrics["study"] == STUDY1
    assert metrics.loc[study1, "emg_FCU"].isna().all()  # no EMG in study 1: empty, not zero
    assert metrics.loc[~study1, "emg_FCU"].notna().all()  # including participant 03 (MVC from the MVC trials)


def test_effects_come_out_as_generated(result):
    """The fixture scales torque by STUDY2_TORQUE per condition: the contrasts recover the percent change."""
    contrasts = pd.read_csv(result.out_dir / "tables" / "study2_contrasts.csv")
    row = contrasts.loc[(contrasts["metric"] == "torque_mean_abs_nm") & (contrasts["trajectory"] == "triangle_8dps")
                        & (contrasts["contrast"] == "static - none")].iloc[0]
    assert row["percent_change_vs_none"] == pytest.approx(100 * (STUDY2_TORQUE["static"] - 1), abs=6)
    assert row["significant"]
    tests = pd.read_csv(result.out_dir / "tables" / "study1_paired_tests.csv")
    large = tests.loc[tests["actuator"] == "large_pouch"]
    assert set(large["pair"]) == {"S3-D3"} and set(large["trajectory"]) == {"sine_1.0Hz"}
    replication = pd.read_csv(result.out_dir / "tables" / "replication.csv", keep_default_na=False)
    rep = replication.loc[(replication["metric"] == "torque_mean_abs_nm") & (replication["trajectory"] == "triangle_8dps")
                          & (replication["condition"] == "static")].iloc[0]
    assert rep["published"] == "-64" and rep["agrees"] == "yes"
    assert float(rep["this_study"]) == pytest.approx(row["percent_change_vs_none"])


def test_every_figure_has_its_csv_and_no_format_was_rendered(result):
    figures = result.out_dir / "figures"
    stems = {p.stem for p in figures.glob("*.csv")}
    expected = {f"{STUDY1}_nrmse_lag_by_model", f"{STUDY1}_nrmse_lag_by_pouch", f"{STUDY2}_acceleration_by_condition",
                f"{STUDY2}_torque_emg_change_by_speed", f"{STUDY2}_reaching_change_and_finish_time",
                f"{STUDY2}_example_reaching", f"{STUDY2}_example_tracking_triangle_8dps",
                f"{STUDY2}_example_tracking_triangle_80dps", f"{STUDY2}_torque_kinematics_by_trial",
                f"{STUDY2}_emg_by_trial", "fig2b_effort_response"}
    assert expected <= stems
    calibration = {s for s in stems if s.startswith("calibration_")}
    assert len(calibration) == 3 + 2 + 3  # one per analysed session with a calibration trial
    assert len({s for s in stems if s.startswith("quality_")}) == len(result.sessions)  # one per session
    assert sorted(p.suffix for p in figures.iterdir()) == [".csv"] * len(stems)  # figure_formats=()
    assert sorted(result.figures) == sorted(figures.iterdir())
    example = pd.read_csv(figures / f"{STUDY2}_example_tracking_triangle_8dps.csv")
    assert {"t", "target_deg", "theta_deg", "u_kpa", "torque_nm", "env_FCU"} <= set(example.columns)
    assert set(example["condition"]) == {"none", "static", "dynamic", "dynamic_nolpv"}


def test_report_links_everything_and_lists_exclusions(result):
    report = result.report.read_text()
    for path in [*result.tables.values(), *result.figures]:
        rel = path.relative_to(result.out_dir).as_posix()
        assert f"({rel})" in report, rel
    assert "exosuit-studyrunner" in report
    assert "session status is 'aborted'" in report
    assert "simulated session (pass --include-simulated" in report
    assert "tracking_static_80dps | kin.tsv: sha256 differs" in report
    assert "MVC trial results" in report
    assert "## Replication of the published results" in report
    assert "Section V-B-2 (Fig. 7a)" in report
    summary = (result.out_dir / "tables" / "summary.md").read_text()
    assert "For triangle_8dps, relative to no control, the static controller reduced the interaction torque by" in summary
    assert "For the sine_1.0Hz trajectory" in summary
    assert "\\begin{tabular}" in (result.out_dir / "tables" / "summary.tex").read_text()


def test_progress_is_reported(result):
    messages = result.progress_messages
    assert messages[0] == "sessions: searching"
    metrics = [m for m in messages if m.startswith("metrics ")]
    assert metrics[0].startswith("metrics 1/") and metrics[-1].startswith(f"metrics {len(result.metrics) + 1}/")
    assert any(m.startswith("figure ") for m in messages) and messages[-1] == "report"
    assert result.report_path == result.report


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
def test_rerun_through_cli_gives_identical_files(result, data_dir, tmp_path, capsys):
    out = tmp_path / "again"
    assert main(["analyze", str(data_dir), "--out", str(out), "--figure-formats", "none"]) == 0
    printed = capsys.readouterr()
    assert f"report: {out / 'report.md'}" in printed.out
    assert all(line.startswith("analyze: ") for line in printed.err.splitlines())  # progress, not a terminal
    first = sorted(p.relative_to(result.out_dir) for p in result.out_dir.rglob("*") if p.is_file())
    second = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert first == second
    for rel in first:
        if rel.suffix in (".csv", ".png", ".pdf", ".tex") or rel.name == "summary.md":
            assert (result.out_dir / rel).read_bytes() == (out / rel).read_bytes(), rel


@pytest.mark.parametrize("formats", [("gif",), ("png", "svg"), "png"])
def test_unknown_figure_formats_are_refused_before_anything_is_read(tmp_path, formats):
    with pytest.raises(AnalysisError, match="figure format"):
        analyze(tmp_path / "nowhere", tmp_path / "out", figure_formats=formats)
    assert not (tmp_path / "out").exists()


def test_figure_formats_are_written_in_their_own_order():
    assert check_figure_formats(["pdf", "png"]) == ("png", "pdf")
    assert check_figure_formats(["pdf"]) == ("pdf",) and check_figure_formats([]) == ()


@pytest.mark.parametrize("value", ["gif", "png,tiff", ""])
def test_the_command_line_refuses_an_unknown_figure_format_as_a_usage_error(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as usage:  # argparse: the usage, then one line naming the option
        main(["analyze", str(tmp_path), "--out", str(tmp_path / "out"), "--figure-formats", value])
    assert usage.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "argument --figure-formats" in last and "give png, pdf, png,pdf or none" in last


@pytest.mark.slow  # a whole analysis rendering one format: CI runs it (-m slow)
def test_pdf_only_writes_pdfs_beside_the_csvs_and_the_report_links_them(data_dir, tmp_path):
    res = analyze(data_dir, tmp_path / "out", figure_formats=("pdf",))
    figures = res.out_dir / "figures"
    csvs = {p.stem for p in figures.glob("*.csv")}
    assert csvs and {p.stem for p in figures.glob("*.pdf")} == csvs and not list(figures.glob("*.png"))
    report = res.report.read_text()
    assert "](figures/fig2b_effort_response.pdf) ([data](figures/fig2b_effort_response.csv))" in report


def test_published_values_cite_a_section_each():
    published = load_published()
    assert published["source"].str.match(r"^Section (IV-B|V-B-[123])").all()
    assert set(published["study"]) == {1, 2}
    row = published.loc[(published["metric"] == "torque_mean_abs_nm") & (published["trajectory"] == "triangle_8dps")
                        & (published["condition"] == "dynamic")].iloc[0]
    assert (row["value"], row["p_value"]) == (-73, 4.3e-30)  # Section V-B-2: "73% (p=4.3x10^-30)"


@pytest.mark.slow  # two whole analyses, about ten seconds: CI runs it (-m slow)
def test_rerun_into_the_same_folder_leaves_nothing_stale(tmp_path):
    data = tmp_path / "data"
    build_study2(data, participants=("01", "02", "03"), speeds_dps=(8.0,), trials_per_condition=1,
                 calibration_s=8.0, mvc_s=2.0, tracking_s={8.0: 12.0})
    out = tmp_path / "out"
    (out / "figures").mkdir(parents=True)
    stale = out / "figures" / "fig5b_old_study.png"
    stale.write_bytes(b"old")
    (out / "tables").mkdir()
    (out / "tables" / "replication.csv").write_text("old\n")
    analyze(data, out)
    assert not stale.exists()
    # study2_assistance is a shipped study: its replication table is written anew
    assert (out / "tables" / "replication.csv").read_text() != "old\n"
    assert (out / "report.md").is_file()


# --- issue 11, "Outputs never overwrite inputs": analyze --out (studyrunner/storage/guard.py)


def _listing(folder):
    return sorted((p.relative_to(folder), p.stat().st_size) for p in folder.rglob("*"))


def _analyze_refused(capsys, data_dir, out, needle):
    before = _listing(data_dir)
    code = main(["analyze", str(data_dir), "--out", str(out)])
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err_lines) == 1, err_lines
    assert err_lines[0].startswith("studyrunner analyze: error: "), err_lines[0]
    assert needle in err_lines[0]
    assert _listing(data_dir) == before


def test_analyze_refuses_to_write_into_a_session_folder(data_dir, capsys):
    session = next(data_dir.glob("*/sub-*/ses-*"))
    for out in (session, session / "trials", session / "results"):
        _analyze_refused(capsys, data_dir, out, "inside the session folder")


def test_analyze_refuses_the_data_folder_and_a_folder_inside_it(data_dir, capsys):
    for out in (data_dir, data_dir / "results"):
        _analyze_refused(capsys, data_dir, out, "inside the data folder")


@pytest.mark.slow  # several seconds of wall-clock time: CI runs it (-m slow)
@pytest.mark.long(55)
def test_analyze_keeps_a_folder_it_did_not_make_unless_forced_then_owns_it(data_dir, tmp_path, capsys):
    out = tmp_path / "theirs"
    (out / "tables").mkdir(parents=True)
    (out / "report.md").write_text("someone else's report\n", encoding="utf-8")
    _analyze_refused(capsys, data_dir, out, "would replace tables, report.md there; choose another place or pass --force")
    assert (out / "report.md").read_text(encoding="utf-8") == "someone else's report\n"
    assert main(["analyze", str(data_dir), "--out", str(out), "--force", "--figure-formats", "none"]) == 0
    assert (out / "report.md").read_text(encoding="utf-8") != "someone else's report\n"
    assert main(["analyze", str(data_dir), "--out", str(out), "--figure-formats", "none"]) == 0  # now marked as analyze's own: re-run clears it


def _partial_study(tmp_path):
    root = tmp_path / "data"
    folders = build_study2(root, participants=("01", "02", "03"), speeds_dps=(8.0,), trials_per_condition=1,
                           calibration_s=4.0, tracking_s=3.0, reaching_hold_s=0.5)
    rewrite_json(folders[2] / "session.json", status="aborted")  # participant 03 stopped early
    trial = next((folders[2] / "trials").glob("*_reaching_dynamic"))
    manifest = json.loads((folders[2] / "session.json").read_text())
    for record in manifest["trials"]:  # and its last trial never finished
        if trial.name.startswith(f"{record['index']:03d}_"):
            record["status"] = "aborted"
    rewrite_json(folders[2] / "session.json", trials=manifest["trials"])
    return root


def test_a_partial_session_loads_only_on_request_and_only_its_complete_trials(tmp_path):
    root = _partial_study(tmp_path)
    sessions, excluded = load_sessions(root)
    assert len(sessions) == 2
    assert any("session status is 'aborted'" in e.reason and "--include-partial" in e.reason for e in excluded)
    sessions, excluded = load_sessions(root, include_partial=True)
    assert [s.partial for s in sessions] == [False, False, True]
    assert len(sessions[2].trials) == len(sessions[0].trials) - 1
    reasons = [e.reason for e in excluded]
    assert any(r.startswith("partial: session status 'aborted'") for r in reasons)
    assert any(r.startswith("trial status 'aborted'") for r in reasons)


@pytest.mark.slow
def test_include_partial_analyses_the_complete_trials_of_a_session_that_stopped_early(tmp_path):
    root = _partial_study(tmp_path)
    partial = analyze(root, tmp_path / "partial", include_partial=True)
    added = partial.metrics.loc[partial.metrics["participant"].astype(str).str.endswith("03")]
    assert len(added) == 4 + 2  # its complete trials: four conditions at 8 deg/s, two of three reaching
    assert [s.partial for s in partial.sessions] == [False, False, True]
    report = partial.report.read_text()
    assert "partial: session status 'aborted'" in report  # included, and listed
    assert "(partial: aborted)" in report
    assert "session status is 'aborted'" not in report


def test_normalised_tables_are_written_beside_the_raw_summary(result):
    tables = result.out_dir / "tables"
    people = pd.read_csv(tables / "study2_normalised_participants.csv", dtype={"participant": str})
    summary = pd.read_csv(tables / "study2_normalised_summary.csv")
    assert set(people["condition"]) == {"static", "dynamic", "dynamic_nolpv"}
    torque = people.loc[people["metric"] == "torque_mean_abs_nm"]
    assert (torque["ratio_to_none"] < 1.0).all()  # the fixture's assisted torque is lower
    assert set(summary["metric"]) >= {"torque_mean_abs_nm", "accel_mean_abs_deg_s2"}
    speed = pd.read_csv(tables / "condition_summary.csv").query("metric == 'reach_speed_deg_s'")
    assert set(speed["condition"]) == {"none", "static", "dynamic"} and (speed["mean"] > 0).all()


def test_contrasts_state_their_inference_and_benjamini_hochberg_family(result):
    contrasts = pd.read_csv(result.out_dir / "tables" / "study2_contrasts.csv")
    tested = contrasts.loc[contrasts["p_unc"].notna()]
    assert set(tested["inference"]) == {"satterthwaite"}
    assert (tested["df"] > 0).all() and (tested["ci_low"] < tested["ci_high"]).all()
    for (metric, trajectory), family in tested.groupby(["metric", "trajectory"]):
        assert set(family["bh_family"]) == {f"{metric} at {trajectory}: {len(family)} contrasts"}
    at_8 = tested.loc[(tested["trajectory"] == "triangle_8dps") & (tested["metric"] == "torque_mean_abs_nm")]
    assert {"dynamic - static", "dynamic - dynamic_nolpv"} <= set(at_8["contrast"])
    tests1 = pd.read_csv(result.out_dir / "tables" / "study1_paired_tests.csv")
    assert tests1["bh_family"].str.match(r"^(nrmse|lag_norm) at sine_[0-9.]+Hz: [0-9]+ pairs?$").all()


def test_an_unknown_inference_method_is_refused_before_anything_is_read(tmp_path):
    from analysis.errors import AnalysisError

    with pytest.raises(AnalysisError, match="inference must be one of"):
        analyze(tmp_path / "no such folder", tmp_path / "out", inference="kenward-roger")


def test_real_and_simulated_sessions_of_one_study_are_not_pooled(tmp_path):
    # the tests are per (study, simulated, actuator), but summary.md, the figures and the replication
    # table are per study: under --include-simulated they pooled dry runs with real people
    data = tmp_path / "data"
    build_study1(data, participants=("01", "02"))
    build_study1(data, participants=("03",), simulated=True)
    with pytest.raises(AnalysisError, match="holds real and simulated sessions of study1_model_comparison"):
        analyze(data, tmp_path / "results", include_simulated=True, figure_formats=())
    assert not (tmp_path / "results").exists()
