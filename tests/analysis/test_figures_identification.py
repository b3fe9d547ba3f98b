"""Identification figures: the chirp's empirical transfer function (Fig. 4b right) and the inverse
filter's Bode plots (Fig. 4c), checked against known discrete systems generated here."""
from __future__ import annotations

import functools
import multiprocessing as mp
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from fixtures import TrialSpec, kin_frame, write_session
from scipy import signal

from analysis.errors import AnalysisError
from analysis.figures_catalog import figure_kind, figure_sentence
from analysis.figures_identification import (
    chirp_recording,
    empirical_transfer,
    fig4b_chirp_transfer,
    fig4c_inverse_filter,
    participant_sessions,
)
from analysis.sessions import load_sessions
from controller.hammerstein import HammersteinModel, models_to_file
from controller.inverse import butterworth_m, fit_inverse
from controller.lti import DiscreteTF
from controller.static_maps import LinearSpringMap
from data_schema.model_file import ModelFile
from data_schema.session import PlannedTrial, Segment

DT = 0.01
STUDY1 = "study1_model_comparison"
LOOPS_S, CHIRP_S = 20.0, 60.0
MAP_GAIN = 0.3  # deg per kPa of the fixtures' linear static map
ROOT = Path(__file__).resolve().parents[2]


def _plant(f_hz: float, radius: float, zero: float) -> DiscreteTF:
    """Eq. 15 with complex poles at ``f_hz`` of ``radius``, its zero at ``zero`` and unit DC gain."""
    angle = 2 * np.pi * f_hz * DT
    den = [1.0, -2 * radius * np.cos(angle), radius**2]
    b0 = sum(den) / (1.0 - zero)
    return DiscreteTF([b0, -zero * b0], den, DT)


def _chirp(n: int, amplitude: float) -> np.ndarray:
    """The calibration's 0.1 -> 10 Hz logarithmic chirp (Section III-B), starting at 0."""
    t = np.arange(n) * DT
    return amplitude * signal.chirp(t, 0.1, t[-1], 10.0, method="logarithmic", phi=-90)


def _errors(estimate: pd.DataFrame, plant: DiscreteTF) -> tuple[np.ndarray, np.ndarray]:
    """Gain ratio - 1 and phase difference (deg, wrapped) of the estimate against ``plant``."""
    truth = plant.freqresp(estimate["frequency_hz"].to_numpy())
    ratio = estimate["gain"].to_numpy() / np.abs(truth)
    phase = np.exp(1j * np.radians(estimate["phase_deg"].to_numpy())) / np.exp(1j * np.angle(truth))
    return ratio - 1.0, np.degrees(np.angle(phase))


@pytest.mark.parametrize("plant", [_plant(2.0, 0.96, 0.5), _plant(1.0, 0.95, -0.5), _plant(3.0, 0.9, 0.0)],
                         ids=["2Hz_zero+0.5", "1Hz_zero-0.5", "3Hz_zero0"])
def test_welch_estimate_recovers_a_known_system_where_coherence_is_high(plant):
    x = _chirp(int(CHIRP_S / DT), 10.0)
    y = plant.simulate(x)
    y = y + 0.02 * np.std(y) * np.random.default_rng(1).standard_normal(y.size)  # output noise, 2 % of the signal
    estimate = empirical_transfer(x, y, DT)
    assert np.allclose(np.diff(estimate["frequency_hz"]), 0.1)  # 10 s segments
    band = estimate.loc[(estimate["frequency_hz"] >= 0.2) & (estimate["frequency_hz"] <= 5.0)]
    coherent = band.loc[band["coherence"] >= 0.95]
    assert len(coherent) >= 0.9 * len(band)  # the chirp excites the band
    gain_error, phase_error = _errors(coherent, plant)
    assert np.max(np.abs(gain_error)) < 0.06  # measured 2.1-4.5 %, the resonance smoothed by 0.1 Hz bins
    assert np.max(np.abs(phase_error)) < 4.0  # measured 0.8-2.3 deg
    assert np.allclose(estimate["gain_db"], 20 * np.log10(estimate["gain"]))
    above = estimate.loc[estimate["frequency_hz"] > 15.0]  # not excited: noise only
    assert above["coherence"].median() < 0.3


def test_welch_estimate_of_a_pure_delay_has_falling_phase():
    """The sign convention: y lagging x by 5 samples has phase -360 f 5 dt (scipy's csd is conj(X) Y)."""
    x = np.random.default_rng(2).standard_normal(6000)
    y = np.concatenate([np.zeros(5), x[:-5]])
    estimate = empirical_transfer(x, y, DT)
    low = estimate.loc[estimate["frequency_hz"] <= 20.0]
    assert np.allclose(low["phase_deg"], -360.0 * low["frequency_hz"] * 5 * DT, atol=2.0)
    assert np.allclose(low["gain"], 1.0, atol=0.05)
    assert (low["coherence"] > 0.9).all()


@pytest.mark.parametrize("x, y, dt, message", [
    (np.zeros(3000), np.zeros(2999), DT, "differ in length"),
    (np.full(3000, np.nan), np.zeros(3000), DT, "finite"),
    (np.zeros(3000), np.zeros(3000), 0.0, "must be finite and > 0"),
    (np.zeros(1500), np.zeros(1500), DT, "two 10 s segments"),
])
def test_welch_estimate_refuses_unusable_input(x, y, dt, message):
    with pytest.raises(AnalysisError, match=message):
        empirical_transfer(x, y, dt)


# --- figures from session folders ---------------------------------------------------------------

SMALL, LARGE = _plant(1.2, 0.95, 0.4), _plant(0.7, 0.97, -0.3)


@functools.cache
def _models_json(plant: DiscreteTF) -> str:
    static = LinearSpringMap(MAP_GAIN, (-60.0, 60.0))
    fit = {"nrmse": 0.1, "vaf_percent": 99.0, "loops_nrmse": 0.05}
    inverse = fit_inverse(plant).tf
    models = {}
    for k in (1, 2, 3):
        models[f"S{k}"] = HammersteinModel(f"S{k}", static, fit=dict(fit))
        models[f"D{k}"] = HammersteinModel(f"D{k}", static, plant, inverse, fit={**fit, "p_dc_gain": 1.0})
    return models_to_file(models, source_sha256="f" * 64, dt_s=DT, u_range_kpa=(-60.0, 60.0),
                          created_at="2026-01-05T10:00:00+00:00").to_json()


def _calibration_kin(plant: DiscreteTF, seed: int) -> pd.DataFrame:
    """Four concentric loops then the chirp; theta = P(0.3 u) + noise (the Hammerstein plant)."""
    n_loop, n_chirp = int(LOOPS_S / 4 / DT), int(CHIRP_S / DT)
    k = np.arange(4 * n_loop)
    loops = 40.0 * (1.0 - 0.2 * (k // n_loop)) * np.sin(2 * np.pi * k / n_loop)
    u = np.concatenate([loops, _chirp(n_chirp, 30.0)])
    theta = plant.simulate(MAP_GAIN * u)
    theta = theta + 0.02 * np.random.default_rng(seed).standard_normal(theta.size)
    t = np.arange(u.size) * DT
    return kin_frame(t, np.full(t.size, np.nan), theta, u_kpa=u)


def _session(root: Path, pid: str, actuator: str, plant: DiscreteTF | None, stamp: str, *, chirp: bool = True):
    planned = PlannedTrial(index=1, block_id="calib", kind="calibration", planned_duration_s=LOOPS_S + CHIRP_S)
    segments = [Segment(name=f"loop{i + 1}", t_start_s=i * LOOPS_S / 4, t_end_s=(i + 1) * LOOPS_S / 4)
                for i in range(4)]
    if chirp:
        segments.append(Segment(name="chirp", t_start_s=LOOPS_S, t_end_s=LOOPS_S + CHIRP_S))
    spec = TrialSpec(planned=planned, kin=_calibration_kin(plant or SMALL, int(stamp[-4:])), emg_rate_hz=None,
                     segments=segments, reference={"kind": "calibration", "chirp_start_hz": 0.1, "chirp_end_hz": 10.0})
    return write_session(root, study_id=STUDY1, participant_id=pid, trials=[spec], stamp=stamp, actuator=actuator,
                         emg=False, models_json=_models_json(plant) if plant is not None else None)


@pytest.fixture(scope="module")
def two_pouches(tmp_path_factory):
    """Participant 01 with a small- and a large-pouch session; 02 with one session and no models file."""
    root = tmp_path_factory.mktemp("identification") / "data"
    _session(root, "01", "large_pouch", LARGE, "20260105T110000")
    _session(root, "01", "small_pouch", SMALL, "20260105T150000")
    _session(root, "02", "small_pouch", None, "20260105T120000")
    sessions, _ = load_sessions(root)
    return sessions


def test_sessions_are_grouped_by_participant_small_pouch_first(two_pouches):
    groups = participant_sessions(two_pouches, STUDY1)
    assert [[s.actuator for s in group] for group in groups] == [["small_pouch", "large_pouch"]]  # 02: no models
    assert participant_sessions(two_pouches, "other_study") == []


def test_chirp_recording_is_the_static_maps_output_on_the_chirp(two_pouches):
    small = participant_sessions(two_pouches, STUDY1)[0][0]
    recording = chirp_recording(small)
    kin = small.trials_of("calibration")[0].kin()
    on_chirp = kin["t"].to_numpy() >= LOOPS_S - 1e-9
    assert recording.v_deg.size == recording.theta_deg.size == int(CHIRP_S / DT)
    assert np.allclose(recording.v_deg, MAP_GAIN * kin["u_kpa"].to_numpy()[on_chirp])
    assert np.array_equal(recording.theta_deg, kin["theta_deg"].to_numpy()[on_chirp])
    assert recording.band_hz == (0.1, 10.0)


def _drawn(draw, content: str, two_pouches, tmp_path) -> tuple[str, pd.DataFrame]:
    """Participant 01's figure by ``draw``: its stem (the three files checked) and its CSV."""
    paths = draw(participant_sessions(two_pouches, STUDY1)[0], tmp_path, STUDY1)
    stem = f"{STUDY1}_{content}_sub-01"
    assert [p.name for p in paths] == [f"{stem}.csv", f"{stem}.png", f"{stem}.pdf"]
    return stem, pd.read_csv(paths[0])


def test_fig4b_puts_each_pouchs_empirical_response_beside_its_fitted_plant(two_pouches, tmp_path):
    stem, data = _drawn(fig4b_chirp_transfer, "chirp_transfer_function", two_pouches, tmp_path)
    assert set(data["label"]) == {"small pouch", "large pouch"}
    assert set(data["curve"]) == {"empirical", "P(z) D3"}
    for label, plant, other in (("small pouch", SMALL, LARGE), ("large pouch", LARGE, SMALL)):
        mine = data.loc[data["label"] == label]
        empirical = mine.loc[(mine["curve"] == "empirical") & (mine["coherence"] >= 0.95)
                             & mine["frequency_hz"].between(0.2, 5.0)].assign(gain=lambda d: 10 ** (d["gain_db"] / 20))
        assert len(empirical) >= 30
        gain_error, phase_error = _errors(empirical, plant)
        # measured 4.2 % and 1.9 deg (small), 5.0 % and 3.7 deg (large: the 0.1 Hz bins smooth its resonance)
        assert np.max(np.abs(gain_error)) < 0.06 and np.max(np.abs(phase_error)) < 5.0
        wrong_gain, _ = _errors(empirical, other)
        assert np.max(np.abs(wrong_gain)) > 0.3  # each session is compared with its own P(z)
        fitted = mine.loc[mine["curve"] == "P(z) D3"]
        response = plant.freqresp(fitted["frequency_hz"].to_numpy())
        assert np.allclose(fitted["gain_db"], 20 * np.log10(np.abs(response)), atol=1e-3)  # the CSV keeps 6 digits
        assert np.allclose(fitted["phase_deg"], np.degrees(np.unwrap(np.angle(response))), atol=1e-3)  # the CSV keeps 6 digits
        assert mine["frequency_hz"].between(0.1, 10.0).all()
    assert figure_kind(stem)[0].paper == "Fig. 4b right"
    assert "sub-01" in figure_sentence(stem)


def test_fig4c_draws_f_times_p_against_the_reference_model(two_pouches, tmp_path):
    stem, data = _drawn(fig4c_inverse_filter, "inverse_filter_bode", two_pouches, tmp_path)
    reference = butterworth_m(DT)
    for label, plant in (("small pouch", SMALL), ("large pouch", LARGE)):
        mine = data.loc[data["label"] == label]
        entry = ModelFile.from_json(_models_json(plant)).models["D3"].inverse  # F(z) as the session stores it
        inverse = DiscreteTF(entry.num, entry.den, DT)
        for curve in ("F(z)P(z)", "F(z)", "M(z)"):
            sel = mine.loc[mine["curve"] == curve]
            assert len(sel) == 200
            f = sel["frequency_hz"].to_numpy()
            h = {"F(z)P(z)": inverse.freqresp(f) * plant.freqresp(f), "F(z)": inverse.freqresp(f),
                 "M(z)": reference.freqresp(f)}[curve]
            assert np.allclose(sel["gain_db"], 20 * np.log10(np.abs(h)), atol=1e-3)  # the CSV keeps 6 digits
            assert np.allclose(sel["phase_deg"], np.degrees(np.unwrap(np.angle(h))), atol=1e-3)  # the CSV keeps 6 digits
        fp = mine.loc[(mine["curve"] == "F(z)P(z)") & (mine["frequency_hz"] <= 1.0), "gain_db"]
        assert np.max(np.abs(fp)) < 1.0  # F inverts P where L(z) weights the fit (Eq. 17)
    assert figure_kind(stem)[0].paper == "Fig. 4c"


def test_no_figure_without_a_usable_session(two_pouches, tmp_path):
    without_models = [s for s in two_pouches if s.participant_id == "02"]
    assert fig4b_chirp_transfer(without_models, tmp_path, STUDY1) == []
    assert fig4c_inverse_filter(without_models, tmp_path, STUDY1) == []
    root = tmp_path / "data"
    _session(root, "03", "small_pouch", SMALL, "20260105T130000", chirp=False)
    sessions, _ = load_sessions(root)
    assert chirp_recording(sessions[0]) is None
    assert fig4b_chirp_transfer(sessions, tmp_path / "fig", STUDY1) == []
    assert len(fig4c_inverse_filter(sessions, tmp_path / "fig", STUDY1)) == 3  # F and P need no chirp


# --- the shipped study-1 protocols, end to end ---------------------------------------------------

def _dry_run(job: tuple[str, str, str]) -> tuple[str, str | None, str]:
    protocol, participant, data_dir = job
    from studyrunner.session import RunOptions, start_session

    outcome = start_session(ROOT / "protocols" / protocol, participant,
                            RunOptions(data_dir=Path(data_dir), dry_run=True, display=False))
    return outcome.status, outcome.reason, str(outcome.path)


@pytest.mark.slow
@pytest.mark.long(74)
def test_both_study1_sessions_give_figs_4b_4c_and_5b(tmp_path):
    """Two simulated participants through the small- and the large-pouch protocols as shipped
    (about a minute on two cores), then analyze."""
    from analysis.pipeline import analyze
    from data_schema.session import SessionManifest

    data = tmp_path / "data"
    jobs = [(protocol, pid, str(data)) for protocol in ("study1_model_comparison.yaml", "study1_large_pouch.yaml")
            for pid in ("P01", "P02")]
    with mp.get_context("spawn").Pool(2) as pool:
        outcomes = pool.map(_dry_run, jobs, chunksize=1)
    assert [status for status, _, _ in outcomes] == ["complete"] * 4, outcomes
    manifests = [SessionManifest.model_validate_json((Path(path) / "session.json").read_text())
                 for _, _, path in outcomes]
    for small, large in ((manifests[0], manifests[2]), (manifests[1], manifests[3])):
        assert (small.rig["actuator"], large.rig["actuator"]) == ("small_pouch", "large_pouch")
        assert small.rig["simulation"] == large.rig["simulation"]  # the same simulated person
        assert small.study_id == large.study_id == STUDY1
    result = analyze(data, tmp_path / "results", include_simulated=True, figure_formats=("png",))  # PDFs: elsewhere
    figures = tmp_path / "results" / "figures"
    for stem in (f"{STUDY1}_nrmse_lag_by_pouch", *(f"{STUDY1}_{content}_sub-{pid}" for pid in ("P01", "P02")
                                                     for content in ("chirp_transfer_function", "inverse_filter_bode"))):
        for suffix in (".csv", ".png"):
            assert (figures / f"{stem}{suffix}") in result.figures, stem + suffix
    pouch = pd.read_csv(figures / f"{STUDY1}_nrmse_lag_by_pouch.csv")
    bars = pouch.loc[pouch["layer"] == "bar"]
    assert set(zip(bars["actuator"], bars["condition"], strict=True)) == {
        (a, m) for a in ("small_pouch", "large_pouch") for m in ("S3", "D3")}
    assert (bars["n_participants"] == 2).all()
    transfer = pd.read_csv(figures / f"{STUDY1}_chirp_transfer_function_sub-P01.csv")
    assert set(transfer["actuator"]) == {"small_pouch", "large_pouch"}
    assert set(transfer["curve"]) == {"empirical", "P(z) D3"}
    bode = pd.read_csv(figures / f"{STUDY1}_inverse_filter_bode_sub-P02.csv")
    assert set(bode["curve"]) == {"F(z)P(z)", "F(z)", "M(z)"}
    assert set(bode["actuator"]) == {"small_pouch", "large_pouch"}
