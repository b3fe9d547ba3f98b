"""Identification figures (Sections III-B, III-C): the chirp's empirical transfer function beside the
fitted P(z) (Fig. 4b right) and the inverse filter F(z)P(z) against M(z) (Fig. 4c).

Both are drawn once per participant of a study, one curve per session, so a participant who ran
the study-1 sessions with the small and the large pouch has both pouches in one figure, as in the
paper. Each figure has its CSV beside it (:func:`analysis.figures.save_figure`), long format:
one row per session, curve and frequency, with exactly the numbers drawn.

Fig. 4b right. The Hammerstein model is u -> N(u) -> v -> P(z) -> theta (Section III-B, Fig. 4a-i).
The linear part's input is the intermediate signal v: the recorded calibration input run through
the session's D3 static map (Preisach; memory carried from the start of the first loop, as the
identification does, :mod:`controller.identify`), and its output is the measured angle. On the
chirp segment, the Welch cross-spectral (H1) estimate ``H = P_vtheta / P_vv`` with its
magnitude-squared coherence is the empirical transfer function "based on spectral analysis";
the fitted P(z) of the session's ``models/models.json`` is drawn beside it. The static map
carries the whole static gain and P(z) has unit DC gain (:mod:`controller.hammerstein`), so both
are in deg/deg.

Fig. 4c. The approximate inverse F(z) of Eq. 16-18 was fitted so that F(z)P(z) follows the
reference model M(z), the 4th-order 10 Hz Butterworth low-pass of Eq. 17
(:func:`controller.inverse.butterworth_m`, the identification's default): the Bode plot of
F(z)P(z), F(z) alone and M(z).

A session without a loadable models file, a calibration trial whose ``kin.tsv`` the models were
identified from (the manifest's sha256 of the file is the models file's ``source_sha256``; the
last complete calibration otherwise) or a chirp segment is left out of the figures; a participant
with no usable session gets no figure.
"""
from __future__ import annotations

__all__ = [
    "DEFAULT_SEGMENT_S",
    "IDENTIFIED_MODEL",
    "BODE_BAND_HZ",
    "empirical_transfer",
    "ChirpRecording",
    "chirp_recording",
    "participant_sessions",
    "fig4b_chirp_transfer",
    "fig4c_inverse_filter",
]

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import signal

from controller.errors import ControllerError
from controller.hammerstein import HammersteinModel, load_models
from controller.inverse import butterworth_m
from data_schema.errors import SchemaError
from data_schema.layout import KIN_FILE
from data_schema.model_file import read_model_file

from . import figures as base
from .errors import AnalysisError
from .figures_catalog import figure_title, study_stem
from .figures_study1 import ACTUATOR_COLORS
from .sessions import SessionData, TrialData

DEFAULT_SEGMENT_S = 10.0
"""Welch segment length, s: 0.1 Hz resolution, 11 half-overlapping Hann segments over the 60 s chirp."""
IDENTIFIED_MODEL = "D3"
"""The model whose static map gives v and whose P(z) and F(z) are drawn: the paper's (Preisach, Fig. 4)."""
BODE_BAND_HZ = (0.05, 20.0)
"""Frequencies of Fig. 4c: from quasi-static to twice M(z)'s 10 Hz cutoff (below the Nyquist frequency)."""
MODEL_POINTS = 200
"""Log-spaced frequencies of each model curve."""
_M_COLOR = "black"


def empirical_transfer(x: np.ndarray, y: np.ndarray, dt_s: float, *,
                       segment_s: float = DEFAULT_SEGMENT_S) -> pd.DataFrame:
    """Empirical transfer function from ``x`` to ``y`` by Welch's cross-spectral method (Fig. 4b right).

    .. math:: \\hat H(f) = \\frac{\\hat P_{xy}(f)}{\\hat P_{xx}(f)}, \\qquad
              \\hat C_{xy}(f) = \\frac{|\\hat P_{xy}(f)|^2}{\\hat P_{xx}(f)\\,\\hat P_{yy}(f)}

    the H1 estimator (noise on the output averages out of :math:`\\hat P_{xy}`), with
    ``scipy.signal.csd`` (:math:`\\hat P_{xy} = \\overline{X} Y` averaged), ``welch`` and
    ``coherence`` on Hann segments of ``segment_s`` seconds with half overlap, each segment's
    mean removed. Where the coherence is near 1 the output is the linear response to the input;
    where it is low (little excitation, noise, nonlinearity) the estimate is unreliable.

    Returns one row per frequency above 0 with ``frequency_hz``, ``gain`` (|H|), ``gain_db``
    (20 log10 |H|), ``phase_deg`` (unwrapped from the lowest frequency up) and ``coherence``.
    Raises :class:`AnalysisError` for inputs of different lengths, non-finite values, a bad
    sample time or a record shorter than two segments.
    """
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if x.size != y.size:
        raise AnalysisError(f"empirical transfer: input and output differ in length ({x.size}, {y.size})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise AnalysisError("empirical transfer: input and output must be finite")
    if not (math.isfinite(dt_s) and dt_s > 0 and math.isfinite(segment_s) and segment_s > 0):
        raise AnalysisError(f"empirical transfer: dt_s ({dt_s}) and segment_s ({segment_s}) must be finite and > 0")
    fs = 1.0 / dt_s
    nperseg = int(round(segment_s * fs))
    if nperseg < 8 or x.size < 2 * nperseg:
        raise AnalysisError(f"empirical transfer: {x.size} samples do not hold two {segment_s:g} s segments "
                            f"of at least 8 samples at {fs:g} Hz")
    spectra = {"fs": fs, "window": "hann", "nperseg": nperseg, "noverlap": nperseg // 2, "detrend": "constant"}
    f, pxy = signal.csd(x, y, **spectra)
    _, pxx = signal.welch(x, **spectra)
    _, coh = signal.coherence(x, y, **spectra)
    keep = (f > 0) & (pxx > 0)
    h = pxy[keep] / pxx[keep]
    gain = np.abs(h)
    with np.errstate(divide="ignore"):
        gain_db = 20.0 * np.log10(gain)
    return pd.DataFrame({"frequency_hz": f[keep], "gain": gain, "gain_db": gain_db,
                         "phase_deg": np.degrees(np.unwrap(np.angle(h))), "coherence": coh[keep]})


@dataclass(frozen=True)
class ChirpRecording:
    """The chirp of one session's calibration: the linear part's input v (the static map's output,
    deg), the measured angle theta (deg), the sample time, the chirp's band and the session's
    identified model (its P(z) and F(z))."""

    v_deg: np.ndarray
    theta_deg: np.ndarray
    dt_s: float
    band_hz: tuple[float, float]
    model: HammersteinModel


def _models(session: SessionData):
    """The session's model file and its models, or None when it has none or it cannot be used."""
    name = session.manifest.models_file
    if not name:
        return None
    try:
        model_file = read_model_file(session.folder / name, expected_sha256=session.manifest.models_sha256)
        return model_file, load_models(model_file)
    except (SchemaError, ControllerError, ValueError):
        return None


def _identified_from(session: SessionData, source_sha256: str) -> TrialData | None:
    """The calibration trial the models were identified from (its kin.tsv's sha256), else the last one."""
    calibrations = session.trials_of("calibration")
    for trial in calibrations:
        if trial.record.files.get(KIN_FILE) == source_sha256:
            return trial
    return calibrations[-1] if calibrations else None


def _span(t: np.ndarray, t0: float, t1: float, dt: float) -> slice:
    eps = 1e-6 * dt
    return slice(int(np.searchsorted(t, t0 - eps)), int(np.searchsorted(t, t1 - eps)))


def chirp_recording(session: SessionData, model: str = IDENTIFIED_MODEL) -> ChirpRecording | None:
    """v and theta on the chirp of ``session``'s calibration (module docstring), None when unusable.

    The calibration input is run through ``model``'s static map from the start of the first
    segment to the end of the chirp, from a reset memory, as :mod:`controller.identify` does.
    """
    loaded = _models(session)
    if loaded is None:
        return None
    model_file, models = loaded
    chosen = models[model]
    trial = _identified_from(session, model_file.source_sha256)
    if trial is None or chosen.plant is None:
        return None
    segments = {s.name: (s.t_start_s, s.t_end_s) for s in trial.sidecar.segments}
    if "chirp" not in segments:
        return None
    try:
        kin = trial.kin()
    except AnalysisError:
        return None
    t, dt = kin["t"].to_numpy(dtype=float), model_file.dt_s
    first = min(t0 for t0, _ in segments.values())
    whole = _span(t, first, segments["chirp"][1], dt)
    chirp = _span(t, *segments["chirp"], dt)
    u = kin["u_kpa"].to_numpy(dtype=float)
    if not np.all(np.isfinite(u[whole])):
        return None
    chosen.static.reset()
    try:
        v = np.asarray(chosen.static.forward_array(u[whole]), dtype=float)
    finally:
        chosen.static.reset()
    offset = chirp.start - whole.start
    v_chirp = v[offset: offset + (chirp.stop - chirp.start)]
    reference = trial.sidecar.reference
    band = (float(reference.get("chirp_start_hz", 0.0)), float(reference.get("chirp_end_hz", 0.5 / dt)))
    return ChirpRecording(v_chirp, kin["theta_deg"].to_numpy(dtype=float)[chirp], dt, band, chosen)


def participant_sessions(sessions: list[SessionData], study: str) -> list[list[SessionData]]:
    """The sessions of ``study`` grouped by participant (participants by id; the small pouch first, as in
    Fig. 5b, then by session id), those with a calibration trial and a models file only."""
    groups: dict[str, list[SessionData]] = {}
    for session in sessions:
        if session.study_id == study and session.manifest.models_file and session.trials_of("calibration"):
            groups.setdefault(session.participant_id, []).append(session)
    return [sorted(groups[p], key=lambda s: (s.actuator != "small_pouch", s.actuator, s.session_id))
            for p in sorted(groups)]


def _curve(frequency_hz: np.ndarray, response: np.ndarray) -> pd.DataFrame:
    """Gain in dB and unwrapped phase of a model's frequency response."""
    return pd.DataFrame({"frequency_hz": frequency_hz, "gain_db": 20.0 * np.log10(np.abs(response)),
                         "phase_deg": np.degrees(np.unwrap(np.angle(response)))})


def _labels(sessions: list[SessionData]) -> list[str]:
    """One label per session: its pouch, with the session id when a pouch is there twice."""
    pouches = [s.actuator for s in sessions]
    return [p.replace("_", " ") + (f" ({s.session_id})" if pouches.count(p) > 1 else "")
            for s, p in zip(sessions, pouches, strict=True)]


def _keys(session: SessionData, label: str) -> dict:
    return {"participant": session.participant_id, "session": session.session_id, "actuator": session.actuator,
            "label": label}


def _model_grid(band_hz: tuple[float, float], dt_s: float) -> np.ndarray:
    lo = band_hz[0] if band_hz[0] > 0 else 0.01
    hi = min(band_hz[1], 0.5 / dt_s * 0.98)
    return np.geomspace(lo, hi, MODEL_POINTS)


def _fig4b_data(sessions: list[SessionData], segment_s: float) -> pd.DataFrame:
    frames = []
    for session, label in zip(sessions, _labels(sessions), strict=True):
        recording = chirp_recording(session)
        if recording is None:
            continue
        try:
            empirical = empirical_transfer(recording.v_deg, recording.theta_deg, recording.dt_s, segment_s=segment_s)
        except AnalysisError:
            continue
        lo, hi = recording.band_hz
        empirical = empirical.loc[(empirical["frequency_hz"] >= lo) & (empirical["frequency_hz"] <= hi)]
        grid = _model_grid(recording.band_hz, recording.dt_s)
        fitted = _curve(grid, recording.model.plant.freqresp(grid))
        frames.append(empirical.drop(columns="gain").assign(curve="empirical", **_keys(session, label)))
        frames.append(fitted.assign(coherence=np.nan, curve=f"P(z) {IDENTIFIED_MODEL}", **_keys(session, label)))
    if not frames:
        return pd.DataFrame()
    data = pd.concat(frames, ignore_index=True)
    return data[["participant", "session", "actuator", "label", "curve", "frequency_hz", "gain_db", "phase_deg",
                 "coherence"]]


def _color(actuator: str, k: int) -> str:
    return ACTUATOR_COLORS.get(actuator, f"C{k + 2}")


def fig4b_chirp_transfer(sessions: list[SessionData], out_dir: Path, study: str, *,
                         segment_s: float = DEFAULT_SEGMENT_S) -> list[Path]:
    """Fig. 4b right: for one participant's sessions, the chirp's empirical transfer function v -> theta
    (Welch H1, :func:`empirical_transfer`) beside the fitted P(z), magnitude, phase and coherence
    against frequency, one colour per pouch. Nothing when no session is usable."""
    data = _fig4b_data(sessions, segment_s)
    if data.empty:
        return []
    participant = str(data["participant"].iloc[0])
    fig = base.new_figure(6.4, 7.0)
    ax_gain, ax_phase, ax_coh = fig.subplots(3, 1, sharex=True)
    for k, (label, part) in enumerate(data.groupby("label", sort=False)):
        color = _color(str(part["actuator"].iloc[0]), k)
        measured = part.loc[part["curve"] == "empirical"]
        fitted = part.loc[part["curve"] != "empirical"]
        for ax, column in ((ax_gain, "gain_db"), (ax_phase, "phase_deg")):
            ax.plot(measured["frequency_hz"], measured[column], "o", ms=2.5, color=color, alpha=0.7,
                    label=f"{label}: empirical (Welch)")
            ax.plot(fitted["frequency_hz"], fitted[column], "-", lw=1.4, color=color,
                    label=f"{label}: fitted P(z) {IDENTIFIED_MODEL}")
        ax_coh.plot(measured["frequency_hz"], measured["coherence"], "-", lw=1.0, color=color, label=label)
    ax_coh.set_ylabel("coherence")
    ax_coh.set_ylim(0.0, 1.05)
    title = f"chirp transfer function v -> theta and fitted P(z), participant {participant}"
    return _finish_bode(fig, (ax_gain, ax_phase, ax_coh), data, out_dir, study, "chirp_transfer_function",
                        participant, title)


def _fig4c_data(sessions: list[SessionData]) -> pd.DataFrame:
    frames = []
    for session, label in zip(sessions, _labels(sessions), strict=True):
        loaded = _models(session)
        if loaded is None:
            continue
        model_file, models = loaded
        model = models[IDENTIFIED_MODEL]
        plant, inverse = model.plant, model.inverse
        if plant is None or inverse is None:
            continue
        grid = np.geomspace(BODE_BAND_HZ[0], min(BODE_BAND_HZ[1], 0.98 * 0.5 / model_file.dt_s), MODEL_POINTS)
        m = butterworth_m(model_file.dt_s)
        responses = {"F(z)P(z)": inverse.freqresp(grid) * plant.freqresp(grid), "F(z)": inverse.freqresp(grid),
                     "M(z)": m.freqresp(grid)}
        for curve, response in responses.items():
            frames.append(_curve(grid, response).assign(curve=curve, **_keys(session, label)))
    if not frames:
        return pd.DataFrame()
    data = pd.concat(frames, ignore_index=True)
    return data[["participant", "session", "actuator", "label", "curve", "frequency_hz", "gain_db", "phase_deg"]]


def fig4c_inverse_filter(sessions: list[SessionData], out_dir: Path, study: str) -> list[Path]:
    """Fig. 4c: Bode plots of the inverse filter for one participant's sessions: F(z)P(z) (solid) and
    F(z) (dotted) per pouch against the reference model M(z) of Eq. 17 (black dashed), the target of
    F's fit (Eq. 16-18). Nothing when no session has a usable D3."""
    data = _fig4c_data(sessions)
    if data.empty:
        return []
    participant = str(data["participant"].iloc[0])
    fig = base.new_figure(6.4, 5.2)
    ax_gain, ax_phase = fig.subplots(2, 1, sharex=True)
    styles = {"F(z)P(z)": ("-", 1.4), "F(z)": (":", 1.2)}
    for k, (label, part) in enumerate(data.groupby("label", sort=False)):
        color = _color(str(part["actuator"].iloc[0]), k)
        reference = part.loc[part["curve"] == "M(z)"]  # the same for every session at one sample time
        for ax, column in ((ax_gain, "gain_db"), (ax_phase, "phase_deg")):
            ax.plot(reference["frequency_hz"], reference[column], "--", lw=1.2, color=_M_COLOR,
                    label="M(z), Eq. 17" if k == 0 else None)
        for curve, (style, width) in styles.items():
            sel = part.loc[part["curve"] == curve]
            for ax, column in ((ax_gain, "gain_db"), (ax_phase, "phase_deg")):
                ax.plot(sel["frequency_hz"], sel[column], style, lw=width, color=color, label=f"{label}: {curve}")
    title = f"inverse filter F(z)P(z) against M(z), model {IDENTIFIED_MODEL}, participant {participant}"
    return _finish_bode(fig, (ax_gain, ax_phase), data, out_dir, study, "inverse_filter_bode", participant, title)


def _finish_bode(fig, axes, data: pd.DataFrame, out_dir: Path, study: str, content: str, participant: str,
                 title: str) -> list[Path]:
    """Labels, grids and legend of a magnitude/phase[/...] figure on shared log-frequency axes, then save it."""
    ax_gain, ax_phase = axes[0], axes[1]
    ax_gain.set_xscale("log")
    ax_gain.set_ylabel("magnitude (dB)")
    ax_phase.set_ylabel("phase (deg)")
    axes[-1].set_xlabel("frequency (Hz)")
    for ax in axes:
        ax.grid(True, which="both", lw=0.3, color="0.85")
    ax_gain.legend(fontsize="x-small", frameon=False)
    fig.suptitle(figure_title(content, title), fontsize=10)
    return base.save_figure(fig, data, out_dir, study_stem(study, content, f"sub-{participant}"))
