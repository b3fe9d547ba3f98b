"""Figures people read (issue 15): each participant on every bar figure, metrics by trial number,
one quality figure per session, names by content, titles with the paper figure, legends of
what ran. Every PNG is opened; every CSV is checked against values computed here from the
per-trial metrics table (an independent groupby, not the figure code's)."""
from __future__ import annotations

import math

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
from fixtures import EMG_CARRIERS_HZ, build_study1, build_study2

from analysis import figures_study1, figures_study2, figures_trials, quality
from analysis.figures_catalog import FIGURE_KINDS, figure_sentence, session_stem, study_stem
from analysis.metrics import metrics_table
from analysis.mixed import study2_tables
from analysis.pipeline import per_group
from analysis.sessions import load_sessions
from analysis.stats import study1_paired_tests
from analysis.tables import condition_summary, study_rows

STUDY1 = "study1_model_comparison"
STUDY2 = "study2_assistance"


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """A small fixture study of both kinds through the tables, and the figures issue 15 adds or changes."""
    root = tmp_path_factory.mktemp("data")
    build_study1(root, participants=("01", "02", "03"), large_pouch=("01", "02"), frequencies_hz=(1.0,),
                 duration_s={1.0: 3.0}, calibration_s=4.0)
    build_study2(root, participants=("01", "02", "03"), speeds_dps=(8.0, 80.0), trials_per_condition=2,
                 calibration_s=4.0, tracking_s=3.0, reaching_hold_s=0.5)
    sessions, _ = load_sessions(root)
    metrics = metrics_table(sessions).frame
    summary = condition_summary(metrics)
    tests1 = per_group(study_rows(metrics, 1), study1_paired_tests, ())[0]
    contrasts = per_group(study_rows(metrics, 2), study2_tables, ())[1]
    out = tmp_path_factory.mktemp("figures")
    paths = {
        "5a": figures_study1.fig5a_model_comparison(summary, tests1, metrics, out, STUDY1),
        "5b": figures_study1.fig5b_pouch_comparison(summary, tests1, metrics, out, STUDY1),
        "6": figures_study2.fig6_acceleration(summary, contrasts, metrics, out, STUDY2),
        "7": figures_study2.fig7_assistance_change(contrasts, metrics, out, STUDY2),
        "8": figures_study2.fig8_reaching(summary, contrasts, metrics, out, STUDY2),
        "trial": figures_trials.metrics_by_trial(metrics, out, STUDY2, "torque_kinematics_by_trial"),
        "quality": quality.quality_figure(next(s for s in sessions if s.study_id == STUDY2), out),
    }
    return {"paths": paths, "metrics": metrics, "sessions": sessions}


def _csv(paths) -> pd.DataFrame:
    return pd.read_csv(paths[0], dtype={"participant": str}, keep_default_na=False, na_values=[""])


def _own_means(metrics: pd.DataFrame, study: str, metric: str) -> pd.DataFrame:
    """Each participant's mean per actuator, trajectory and condition, computed here from the metrics table."""
    rows = metrics.loc[(metrics["study"] == study) & metrics[metric].notna()]
    return rows.groupby(["actuator", "trajectory", "condition", "participant"])[metric].mean()


@pytest.mark.parametrize("name", ["5a", "5b", "6", "7", "8", "trial", "quality"])
def test_each_figure_is_a_csv_a_png_that_is_not_blank_and_a_pdf(drawn, name):
    csv, png, pdf = drawn["paths"][name]
    assert [p.suffix for p in (csv, png, pdf)] == [".csv", ".png", ".pdf"]
    image = mpimg.imread(png)
    assert image.shape[0] > 200 and image.shape[1] > 200
    assert np.ptp(image[..., :3]) > 0.5  # drawn on: not one colour
    assert pdf.read_bytes()[:5] == b"%PDF-"
    assert not _csv(drawn["paths"][name]).empty


def test_files_are_named_by_content(drawn):
    names = {k: v[1].name for k, v in drawn["paths"].items()}
    assert names["7"] == f"{STUDY2}_torque_emg_change_by_speed.png"
    assert names["5a"] == f"{STUDY1}_nrmse_lag_by_model.png"
    assert names["trial"] == f"{STUDY2}_torque_kinematics_by_trial.png"
    assert names["quality"] == "quality_study2_assistance_sub-01_ses-20260201T100000.png"


@pytest.mark.parametrize("name, study, metrics", [
    ("5a", STUDY1, ("nrmse", "lag_norm")), ("5b", STUDY1, ("nrmse", "lag_norm")),
    ("6", STUDY2, ("accel_mean_abs_deg_s2",)), ("8", STUDY2, ("finish_time_s",)),
])
def test_participant_points_are_each_participants_mean(drawn, name, study, metrics):
    data = _csv(drawn["paths"][name])
    if "panel" in data.columns:  # Fig. 6b: the raw panel here, the normalised one below
        data = data.loc[data["panel"] == "raw"]
    points = data.loc[(data["layer"] == "participant") & data["metric"].isin(metrics)]
    assert len(points) > 0
    for metric in metrics:
        own = _own_means(drawn["metrics"], study, metric)
        mine = points.loc[points["metric"] == metric]
        actuators = mine["actuator"] if "actuator" in mine.columns else pd.Series("small_pouch", index=mine.index)
        keys = list(zip(actuators, mine["trajectory"], mine["condition"], mine["participant"], strict=True))
        assert np.allclose(mine["value"], own.loc[keys].to_numpy(), rtol=1e-5)
        bars = data.loc[(data["layer"] == "bar") & (data["metric"] == metric)]
        bar_actuators = bars["actuator"] if "actuator" in bars.columns else pd.Series("small_pouch", index=bars.index)
        shown = set(zip(bar_actuators, bars["trajectory"], bars["condition"], strict=True))
        assert sorted(keys) == sorted(k for k in own.index if k[:3] in shown)  # every participant, every bar


def test_change_points_are_each_participants_change_against_their_own_no_control(drawn):
    data = _csv(drawn["paths"]["7"])
    points = data.loc[data["layer"] == "participant"]
    own = _own_means(drawn["metrics"], STUDY2, "torque_mean_abs_nm")
    torque = points.loc[points["metric"] == "torque_mean_abs_nm"]
    assert len(torque) == 3 * (3 + 2)  # 3 participants x (3 assisted at 8 deg/s + 2 at 80 deg/s)
    for _, row in torque.iterrows():
        key = ("small_pouch", row["trajectory"])
        expected = 100.0 * (own[(*key, row["condition"], row["participant"])] / own[(*key, "none", row["participant"])] - 1)
        assert row["value"] == pytest.approx(expected, rel=1e-5)
    assert set(points["condition"]) == {"static", "dynamic", "dynamic_nolpv"}


def test_fig6_normalised_panel_is_each_participants_change_against_their_own_no_control(drawn):
    data = _csv(drawn["paths"]["6"])
    norm = data.loc[data["panel"] == "normalised"]
    own = _own_means(drawn["metrics"], STUDY2, "accel_mean_abs_deg_s2")
    points = norm.loc[norm["layer"] == "participant"]
    assert len(points) == 3 * 3  # 3 participants x (static, dynamic, dynamic_nolpv) at 8 deg/s
    for _, row in points.iterrows():
        key = ("small_pouch", "triangle_8dps")
        expected = 100.0 * (own[(*key, row["condition"], row["participant"])] / own[(*key, "none", row["participant"])] - 1)
        assert row["value"] == pytest.approx(expected, rel=1e-5)
    bars = norm.loc[norm["layer"] == "bar"].set_index("condition")
    for condition, group in points.groupby("condition"):
        assert bars.loc[condition, "mean"] == pytest.approx(group["value"].mean(), rel=1e-4)  # CSV: 6 digits
        assert bars.loc[condition, "sd"] == pytest.approx(group["value"].std(ddof=1), rel=1e-4)
    assert "none" not in set(bars.index)


def test_trial_number_figure_has_every_participants_value_and_the_mean(drawn):
    data = _csv(drawn["paths"]["trial"])
    metrics = drawn["metrics"]
    rows = metrics.loc[(metrics["study"] == STUDY2) & metrics["torque_mean_abs_nm"].notna()]
    people = data.loc[(data["layer"] == "participant") & (data["metric"] == "torque_mean_abs_nm")]
    assert len(people) == len(rows)
    merged = people.merge(rows.assign(participant=rows["participant"].astype(str)),
                          on=["trajectory", "condition", "trial", "participant"])
    assert np.allclose(merged["value"], merged["torque_mean_abs_nm"], rtol=1e-5)
    means = data.loc[(data["layer"] == "mean") & (data["metric"] == "torque_mean_abs_nm")]
    expected = rows.groupby(["trajectory", "condition", "trial"])["torque_mean_abs_nm"].mean()
    for _, row in means.iterrows():
        assert row["mean"] == pytest.approx(expected[(row["trajectory"], row["condition"], row["trial"])], rel=1e-5)
    assert sorted(set(data["trial"])) == [1, 2]


def test_legends_list_only_the_models_that_ran(tmp_path, monkeypatch):
    summary = pd.DataFrame({"study": "s", "actuator": "small_pouch", "trajectory": "sine_1.0Hz",
                            "condition": ["S3", "D3"], "metric": "nrmse", "n_participants": 3, "n_trials": 3,
                            "mean": [0.2, 0.1], "sd": [0.01, 0.01]})
    drawn = []
    monkeypatch.setattr(figures_study1.base, "save_figure", lambda fig, data, *a, **k: drawn.append(fig) or [])
    figures_study1.fig5a_model_comparison(summary, pd.DataFrame(), pd.DataFrame(), tmp_path, "s")
    (legend,) = drawn[0].legends
    assert [t.get_text() for t in legend.get_texts()] == ["S3", "D3"]
    assert drawn[0].get_suptitle().startswith("Fig. 5a: ")


def test_quality_csv_holds_what_the_session_recorded(drawn):
    data = _csv(drawn["paths"]["quality"])
    session = next(s for s in drawn["sessions"] if s.study_id == STUDY2)
    kin = pd.concat([t.kin() for t in sorted(session.trials, key=lambda t: t.sidecar.trial.index)])
    pressure = data.loc[(data["panel"] == "pressure") & (data["series"] == "p_flex_cmd_kpa")]
    assert 0 < len(pressure) <= quality.MAX_POINTS
    assert pressure["y"].max() == pytest.approx(kin["p_flex_cmd_kpa"].max(), rel=0.05)
    spectrum = data.loc[(data["panel"] == "emg_psd") & (data["series"] == "FCU")]
    # the fixture's EMG is four sinusoids: the four largest spectral values sit at them (1 Hz bins)
    peaks = spectrum.nlargest(4, "y")["x"].to_numpy()
    assert sorted(np.round(peaks)) == pytest.approx(sorted(round(f) for f in EMG_CARRIERS_HZ), abs=1)
    line = data.loc[data["panel"] == "power_line", "x"]
    assert line.tolist() == [50.0]
    assert set(data.loc[data["panel"] == "lateness", "y"]) == {0.0}  # the fixture's ticks are exactly on time


def test_tick_lateness_matches_a_simulated_schedule_with_skipped_deadlines():
    """A loop at 100 Hz whose ticks wake ``late`` after their deadline; a tick more than one
    period late skips the deadlines that passed (studyrunner.loop's rule), as written here."""
    period = 0.01
    rng = np.random.default_rng(3)
    k, wake, late, over = 0, [], [], []
    for i in range(400):
        lateness = 0.035 if i in (50, 200) else 0.013 if i == 300 else rng.uniform(0.0, 0.002)
        now = k * period + lateness
        wake.append(now)
        late.append(lateness)
        over.append(1.0 if lateness > period else 0.0)
        k = math.floor(now / period + 1e-9) + 1 if lateness > period else k + 1
    t = np.asarray(wake) - wake[0]
    got = quality.tick_lateness_s(t, np.asarray(over), period)
    assert np.allclose(got, np.asarray(late) - late[0], atol=1e-9)


def test_power_line_comes_from_session_json_else_50(drawn):
    session = drawn["sessions"][0]
    assert quality.power_line_hz(session) == (50.0, "default, none recorded")
    manifest = session.manifest.model_copy(update={"emg": {"metadata": {"power_line_frequency_hz": 60}}})
    assert quality.power_line_hz(type(session)(manifest=manifest, folder=session.folder, rel=session.rel,
                                               actuator=session.actuator)) == (60.0, "session.json")


def test_every_kind_has_a_sentence_with_its_paper_figure_and_unique_names():
    contents = [k.content for k in FIGURE_KINDS]
    assert len(contents) == len(set(contents))
    assert figure_sentence(study_stem("s", "example_tracking", "triangle_8dps")).startswith(
        "A representative participant at 8dps")
    assert "(Fig. 7)" in figure_sentence(study_stem("study2", "torque_emg_change_by_speed"))
    assert "sub-01, ses-1" in figure_sentence(session_stem("quality", "s", "01", "ses-1"))
    assert figure_sentence("fig2b_effort_response").endswith("(Fig. 2b).")
    assert figure_sentence("something_else") == "Figure."
    assert all(k.paper for k in FIGURE_KINDS)


@pytest.mark.slow  # two simulated demo sessions and their whole analysis: about 20 s
def test_the_demo_draws_participants_trial_numbers_and_a_quality_figure_per_session(tmp_path):
    from analysis.pipeline import analyze
    from studyrunner.demo import run_demo_sessions
    from studyrunner.observer import RunObserver

    run_demo_sessions(tmp_path / "data", 2, RunObserver())
    result = analyze(tmp_path / "data", tmp_path / "results", include_simulated=True)
    pngs = sorted((tmp_path / "results" / "figures").glob("*.png"))
    for png in pngs:
        assert np.ptp(mpimg.imread(png)[..., :3]) > 0.5, png.name
        assert png.with_suffix(".pdf").is_file() and not _csv([png.with_suffix(".csv")]).empty, png.name
    stems = {p.stem for p in pngs}
    assert len([s for s in stems if s.startswith("quality_demo_sub-")]) == len(result.sessions) == 2
    assert {"demo_torque_kinematics_by_trial", "demo_emg_by_trial", "demo_nrmse_lag_by_model"} <= stems
    bars = _csv([tmp_path / "results" / "figures" / "demo_nrmse_lag_by_model.csv"])
    own = _own_means(result.metrics, "demo", "nrmse")
    points = bars.loc[(bars["layer"] == "participant") & (bars["metric"] == "nrmse")]
    keys = [("small_pouch", t, c, p) for t, c, p in zip(points["trajectory"], points["condition"],
                                                         points["participant"], strict=True)]
    assert np.allclose(points["value"], own.loc[keys].to_numpy(), rtol=1e-5)
    assert len(points) == 2 * 2  # two participants x S3, D3
