"""The per-trial metrics table: one row per tracking or reaching trial (Sections IV-A, V-A/V-B).

Columns: ``ID_COLUMNS`` and ``METRIC_COLUMNS`` of :mod:`analysis.columns`, then ``TRACE_COLUMNS``:

- ``nrmse``: RMSE of ``theta_deg`` against ``target_deg`` over the
  reference's peak-to-peak amplitude ``2 * amplitude_deg`` (Section IV-A).
- ``lag_norm``: delay at the cross-correlation peak over the period;
  positive when the wrist lags (Section IV-A, Fig. 5).
- ``torque_mean_abs_nm``: mean absolute interaction torque (Section V-B-2, Fig. 7a).
- ``emg_<muscle>``: mean 300 ms RMS envelope of the 20-450 Hz band-passed EMG
  as a fraction of the session's MVC (Section V-A, Fig. 7b).
- ``tracking_rmse_deg``: RMSE of the angle against the shown target, degrees.
- ``accel_mean_abs_deg_s2``: mean absolute Savitzky-Golay second derivative of
  the encoder angle (smoothness score of Section V-B-1, Fig. 6).
- ``finish_time_s``: time to reach all targets, from the trial's results (Fig. 8).

Where a metric applies: ``nrmse``/``lag_norm`` to periodic tracking (sine,
triangle); ``finish_time_s`` to reaching; ``tracking_rmse_deg`` and
``accel_mean_abs_deg_s2`` to both; torque and EMG to every row that has the
stream. Metrics that do not apply, or whose input is missing, are empty
(NaN), never zero.

Start transient: in tracking trials the first ``TRANSIENT_FRACTION`` (10 %)
of the trial's duration is discarded for every metric, in every condition
alike (the rig, the controller's filters and the participant settle; at
0.1 Hz over 30 s this is 3 s, at 1 Hz over 10 s one period). Filters
(EMG band-pass, acceleration) run over the whole trial and only the
averaging skips the transient, so filter start-up does not leak in. Reaching
trials are used whole: their finish time counts from the first target.

Trial number: the repetition 1..n of a (study, participant, actuator,
trajectory, condition) in the order the trials ran (session, then plan
index), the learning-effect regressor of Section V-A.
"""
from __future__ import annotations

__all__ = [
    "reach_speed_deg_s",
    "TRANSIENT_FRACTION",
    "TRACE_COLUMNS",
    "TABLE_COLUMNS",
    "MetricsTable",
    "SessionMetrics",
    "session_metrics",
    "trajectory_name",
    "reference_period_s",
    "trial_metrics",
    "metrics_table",
]

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from data_schema.channels import MUSCLES

from .columns import ID_COLUMNS, METRIC_COLUMNS, TRIAL_METRICS_COLUMNS
from .errors import AnalysisError, MissingMVCError
from .sessions import METRIC_KINDS, Exclusion, SessionData, TrialData, resolve_mvc
from .signals import emg_envelope, mvc_fraction, nrmse, rmse, second_derivative, xcorr_lag_s

TRANSIENT_FRACTION = 0.10
"""Share of each tracking trial's duration discarded at the start, for every condition."""

TRACE_COLUMNS: tuple[str, ...] = ("actuator", "trial_index", "source")
"""Trailing columns: the session's actuator, the trial's plan index and the session folder."""
TABLE_COLUMNS: tuple[str, ...] = (*TRIAL_METRICS_COLUMNS, *TRACE_COLUMNS)
"""Columns of ``trial_metrics.csv``: :data:`analysis.columns.TRIAL_METRICS_COLUMNS` then the trace columns."""

ProgressCallback = Callable[[str], None]
"""``progress(message)``, e.g. ``"metrics 3/96 study/sub-01/ses-.../trials/003_..."``."""


@dataclass
class MetricsTable:
    """The tidy table, what was left out of it, and a way back from a row to its trial."""

    frame: pd.DataFrame
    exclusions: list[Exclusion] = field(default_factory=list)
    trials: dict[tuple[str, str, int], TrialData] = field(default_factory=dict)
    """``(session rel path, participant, plan index)`` -> trial; the frame's ``source`` column holds the rel path."""
    mvc_sources: dict[str, str] = field(default_factory=dict)
    """Session rel path -> where its MVC values came from (or why there are none)."""

    def to_pandas(self) -> pd.DataFrame:
        return self.frame

    def trial_for(self, row: pd.Series) -> TrialData:
        return self.trials[(row["source"], row["participant"], int(row["trial_index"]))]


def trajectory_name(trial: TrialData) -> str:
    """``sine_<f:.1f>Hz``, ``triangle_<int speed>dps`` or ``reaching``."""
    if trial.kind == "target_reaching":
        return "reaching"
    kind, value = _reference_shape(trial)
    if kind == "sine":
        return f"sine_{value:.1f}Hz"
    if kind == "triangle":
        return f"triangle_{int(round(value))}dps"
    raise AnalysisError(f"trial {trial.sidecar.trial.index}: no sine or triangle reference to name")


def reference_period_s(trial: TrialData) -> float:
    """Period of the tracking reference: ``1 / f`` (sine) or ``4 A / v`` (triangle, Section V-A)."""
    kind, value = _reference_shape(trial)
    if kind == "sine":
        return 1.0 / value
    return 4.0 * _amplitude_deg(trial) / value


def trial_metrics(trial: TrialData, mvc_mv: dict[str, float] | None, *,
                  emg_problems: list[str] | None = None) -> dict[str, float]:
    """Every metric of one trial (NaN where it does not apply); see the module docstring.

    An EMG stream that gives no activation (unreadable, shorter than the 300 ms window, nothing
    after the start transient) raises :class:`AnalysisError` like any other problem, unless
    ``emg_problems`` is a list: then only the EMG columns stay empty and the reason is appended.
    """
    out = {name: math.nan for name in METRIC_COLUMNS}
    kin = trial.kin()
    t = kin["t"].to_numpy()
    theta = kin["theta_deg"].to_numpy()
    target = kin["target_deg"].to_numpy()
    tracking = trial.kind in ("feedforward_tracking", "assisted_tracking")
    t_from = t[0] + (TRANSIENT_FRACTION * (t[-1] - t[0]) if tracking else 0.0)
    keep = t >= t_from
    rate_hz = _rate(t)

    if tracking:
        ok = keep & np.isfinite(target)
        if ok.sum() < 4:
            raise AnalysisError("tracking trial has fewer than 4 samples with a target after the start transient")
        period = reference_period_s(trial)
        out["nrmse"] = nrmse(target[ok], theta[ok], 2.0 * _amplitude_deg(trial))
        # lags from a quarter period of lead to three quarters of lag: a slow static model at
        # 2 Hz can lag by more than half a period, which a symmetric window would fold over
        _, target_even, theta_even = _on_loop_grid(t[ok], rate_hz, target[ok], theta[ok])
        lag_s = xcorr_lag_s(target_even, theta_even, rate_hz, 0.75 * period, max_lead_s=0.25 * period)
        out["lag_norm"] = lag_s / period
        out["tracking_rmse_deg"] = rmse(target[ok], theta[ok])
    elif trial.kind == "target_reaching":
        ok = keep & np.isfinite(target)
        if ok.any():
            out["tracking_rmse_deg"] = rmse(target[ok], theta[ok])
        finish = trial.sidecar.results.get("finish_time_s")
        if isinstance(finish, int | float) and not isinstance(finish, bool) and math.isfinite(finish):
            out["finish_time_s"] = float(finish)
        tolerance = (trial.sidecar.reference or {}).get("tolerance_deg", DEFAULT_TOLERANCE_DEG)
        out["reach_speed_deg_s"] = reach_speed_deg_s(t, theta, target, float(tolerance))

    grid, theta_even = _on_loop_grid(t, rate_hz, theta)
    accel = second_derivative(theta_even, rate_hz)
    out["accel_mean_abs_deg_s2"] = float(np.mean(np.abs(accel[grid >= t_from])))

    torque = kin["torque_nm"].to_numpy()[keep]
    torque = torque[np.isfinite(torque)]
    if torque.size:
        out["torque_mean_abs_nm"] = float(np.mean(np.abs(torque)))

    try:
        out.update(_emg_metrics(trial, mvc_mv, t_from))
    except AnalysisError as error:
        if emg_problems is None:
            raise
        emg_problems.append(str(error))
    return out


def _emg_metrics(trial: TrialData, mvc_mv: dict[str, float] | None, t_from: float) -> dict[str, float]:
    """``emg_<muscle>``: the mean MVC fraction of each muscle's envelope after ``t_from`` (Section V-A)."""
    loaded = trial.emg()
    if loaded is None or not mvc_mv:
        return {}
    frame, emg_rate = loaded
    muscles = [m for m in MUSCLES if m in frame.columns and m in mvc_mv]
    if not muscles:
        return {}
    env = emg_envelope(frame[muscles].to_numpy(), emg_rate)
    window = frame["t"].to_numpy() >= t_from
    if not window.any():
        raise AnalysisError("emg.tsv has no samples after the start transient")
    return {f"emg_{muscle}": mvc_fraction(env[window, i], mvc_mv[muscle]) for i, muscle in enumerate(muscles)}


@dataclass
class SessionMetrics:
    """One session's share of the metrics table, computed on its own (in a worker process if need be)."""

    rel: str
    mvc_mv: dict[str, float] | None
    mvc_source: str
    mvc_exclusion: Exclusion | None
    rows: list[dict]
    """One row per trial that gave metrics, in the session's trial order (``trial_index`` identifies it)."""
    exclusions: list[Exclusion]
    """Trials whose metrics could not be computed."""
    done: list[str]
    """Every metric trial's folder in order, for the progress lines."""


def _session_mvc(session: SessionData) -> tuple[dict[str, float] | None, str, Exclusion | None]:
    """The session's MVC values, where they came from, and the exclusion line when EMG columns stay empty."""
    try:
        values, source = resolve_mvc(session)
    except MissingMVCError as error:
        has_emg = any(t.has_emg() for t in session.trials_of(*METRIC_KINDS))
        excluded = Exclusion("metric", session.rel, str(error).split(": ", 1)[-1]) if has_emg else None
        return None, "none" if has_emg else "not needed (no EMG)", excluded
    missing = [m for m in MUSCLES if m not in values and any(t.has_emg() for t in session.trials)]
    excluded = (Exclusion("metric", session.rel, f"no MVC for {', '.join(missing)}: those EMG columns are empty")
                if missing else None)
    return values, source, excluded


def session_metrics(session: SessionData, progress: ProgressCallback | None = None,
                    counter: tuple[int, int] = (0, 0)) -> SessionMetrics:
    """The metric rows of one session's tracking/reaching trials (see :func:`metrics_table`).

    ``progress`` gets ``metrics k/n <trial>`` before each trial, ``k`` counting on from
    ``counter[0]`` out of ``counter[1]``.
    """
    mvc, source, mvc_exclusion = _session_mvc(session)
    part = SessionMetrics(rel=session.rel, mvc_mv=mvc, mvc_source=source, mvc_exclusion=mvc_exclusion, rows=[],
                          exclusions=[], done=[])
    for trial in session.trials_of(*METRIC_KINDS):
        part.done.append(trial.rel)
        if progress is not None:
            progress(f"metrics {counter[0] + len(part.done)}/{counter[1]} {trial.rel}")
        emg_problems: list[str] = []
        try:
            values = trial_metrics(trial, mvc, emg_problems=emg_problems)
            trajectory = trajectory_name(trial)
        except AnalysisError as error:
            part.exclusions.append(Exclusion("trial", trial.rel, str(error)))
            continue
        part.exclusions.extend(Exclusion("metric", trial.rel, f"EMG columns left empty: {problem}")
                               for problem in emg_problems)
        planned = trial.sidecar.trial
        part.rows.append({
            "study": session.study_id,
            "participant": session.participant_id,
            "session": session.session_id,
            "block": planned.block_id,
            "trajectory": trajectory,
            "condition": planned.condition or "",
            "trial": planned.repetition,
            "simulated": bool(session.simulated),
            "actuator": session.actuator,
            "trial_index": planned.index,
            "source": session.rel,
            **values,
        })
    return part


def metrics_table(sessions: list[SessionData], progress: ProgressCallback | None = None,
                  parts: list[SessionMetrics] | None = None) -> MetricsTable:
    """One row per complete tracking/reaching trial of ``sessions``, sorted by the ID columns.

    A trial whose streams fail their checks, or whose metrics cannot be
    computed, is left out and listed in ``exclusions`` with the reason; a
    session without MVC keeps its rows with the EMG columns empty and is
    listed too. ``parts``: each session's :func:`session_metrics`, computed
    already (by worker processes; ``progress`` is then not called).
    """
    if parts is None:
        total = sum(len(s.trials_of(*METRIC_KINDS)) for s in sessions)
        parts = []
        for session in sessions:
            parts.append(session_metrics(session, progress, (sum(len(p.done) for p in parts), total)))
    result = MetricsTable(frame=pd.DataFrame())
    rows: list[dict] = []
    for session, part in zip(sessions, parts, strict=True):
        result.mvc_sources[session.rel] = part.mvc_source
        if part.mvc_exclusion is not None:
            result.exclusions.append(part.mvc_exclusion)
        by_index = {t.sidecar.trial.index: t for t in session.trials_of(*METRIC_KINDS)}
        for row in part.rows:
            result.trials[(session.rel, session.participant_id, row["trial_index"])] = by_index[row["trial_index"]]
        rows += part.rows
    result.exclusions += [e for part in parts for e in part.exclusions]
    frame = pd.DataFrame(rows, columns=list(TABLE_COLUMNS))
    if not frame.empty:
        frame = _number_trials(frame)
        frame = frame.sort_values(list(ID_COLUMNS) + ["trial_index"], kind="mergesort").reset_index(drop=True)
    result.frame = frame
    return result


def _number_trials(frame: pd.DataFrame) -> pd.DataFrame:
    """``trial``: the planned repetition (never recounted from the rows that survived, so a
    lost trial does not shift the later ones); a participant's later sessions of the same
    group continue after the earlier sessions' highest repetition."""
    frame = frame.sort_values(["session", "trial_index"], kind="mergesort")
    keys = ["study", "participant", "simulated", "actuator", "trajectory", "condition"]
    per_session = frame.groupby([*keys, "session"], sort=False)["trial"].max()
    offsets = per_session.groupby(level=keys, sort=False).transform(
        lambda s: s.shift(fill_value=0).cumsum())
    frame["trial"] = frame["trial"] + offsets.reindex(
        pd.MultiIndex.from_frame(frame[[*keys, "session"]])).to_numpy()
    return frame


DEFAULT_TOLERANCE_DEG = 2.5
"""Target tolerance when ``trial.json`` gives none (Section V-A: "within 2.5 deg of the target")."""


def reach_speed_deg_s(t_s: np.ndarray, theta_deg: np.ndarray, target_deg: np.ndarray, tolerance_deg: float) -> float:
    """Self-selected reaching speed of one target-reaching trial, deg/s (Section V-A).

    "The users were told to move to each of the targets at a speed they were comfortable with"
    (Section V-A). For each target (a run of samples with one ``target_deg``), the distance from
    the wrist to the target's tolerance band when it appeared, ``|target - theta| - tolerance``,
    over the time until the wrist first came within the band; the trial's value is the mean over
    its targets. Targets that appeared with the wrist already inside the band, or were never
    reached (timeouts), have no movement to time and are left out; NaN when none is left.
    """
    t_s, theta, target = (np.asarray(a, dtype=float) for a in (t_s, theta_deg, target_deg))
    ok = np.isfinite(t_s) & np.isfinite(theta) & np.isfinite(target)
    t_s, theta, target = t_s[ok], theta[ok], target[ok]
    if t_s.size < 2:
        return math.nan
    starts = np.flatnonzero(np.r_[True, target[1:] != target[:-1]])
    ends = np.r_[starts[1:], target.size]
    speeds = []
    for start, end in zip(starts, ends, strict=True):
        distance = abs(target[start] - theta[start]) - tolerance_deg
        if distance <= 0.0:
            continue
        inside = np.flatnonzero(np.abs(theta[start:end] - target[start]) <= tolerance_deg)
        if inside.size == 0:
            continue
        elapsed = t_s[start + inside[0]] - t_s[start]
        if elapsed > 0.0:
            speeds.append(distance / elapsed)
    return float(np.mean(speeds)) if speeds else math.nan


def _reference_shape(trial: TrialData) -> tuple[str, float]:
    ref = trial.sidecar.reference or {}
    planned = trial.sidecar.trial
    kind = ref.get("kind")
    if kind == "sine" and _positive(ref.get("frequency_hz")):
        return "sine", float(ref["frequency_hz"])
    if kind == "triangle" and _positive(ref.get("speed_dps")):
        return "triangle", float(ref["speed_dps"])
    if planned.parameter_unit == "hz" and _positive(planned.parameter_value):
        return "sine", float(planned.parameter_value)
    if planned.parameter_unit == "dps" and _positive(planned.parameter_value):
        return "triangle", float(planned.parameter_value)
    raise AnalysisError(f"trial {planned.index}: trial.json gives no frequency or speed for its reference")


def _amplitude_deg(trial: TrialData) -> float:
    for source in (trial.sidecar.reference or {}, trial.sidecar.trial.details):
        value = source.get("amplitude_deg")
        if _positive(value):
            return float(value)
    raise AnalysisError(f"trial {trial.sidecar.trial.index}: trial.json gives no reference amplitude_deg")


def _positive(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def _on_loop_grid(t: np.ndarray, rate_hz: float, *signals: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(grid, *signals on it)``: the loop's even time grid over ``t``'s span and each signal
    interpolated onto it (linearly). The filters and the cross-correlation assume even sampling,
    and ticks the loop skipped after an overrun leave gaps in ``t`` (review: 1 % skipped ticks made
    an 8 deg/s triangle's mean |acceleration| 72 % too large). An evenly sampled ``t`` is returned
    with the signals themselves, to the last digit."""
    n = int(round((t[-1] - t[0]) * rate_hz)) + 1
    grid = t[0] + np.arange(n) / rate_hz
    if n == t.size and np.allclose(grid, t, rtol=0.0, atol=0.25 / rate_hz):
        return (t, *signals)
    return (grid, *(np.interp(grid, t, x) for x in signals))


def _rate(t: np.ndarray) -> float:
    if t.size < 2:
        raise AnalysisError("kin.tsv has fewer than two samples")
    return float(1.0 / np.median(np.diff(t)))
