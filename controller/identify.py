"""Identification entry point: one calibration recording -> the six models S1-D3 (Sections III-B, III-C, IV-A).

:func:`identify` takes the 140 s calibration recording (four concentric
loops then a 60 s chirp, Section III-B) and its segments exactly as the
runner writes them in ``trial.json``, and returns an
:class:`IdentificationResult`:

1. the loops give the static maps S1 (linear spring), S2 (polynomial) and
   S3 (Preisach / Everett), :func:`controller.static_models.fit_static_maps`;
2. for each static map the recorded input is run through the map (memory
   carried from the start of the first loop to the end of the chirp) and
   P(z) of Eq. 15 is fitted by output error on the chirp (Eq. 13), giving
   D1-D3 (each static map with its own P); for S3/D3 that two-step estimate is
   refined (:func:`controller.refine.refine_hammerstein`): P(z) fitted on the chirp with
   the static part left free, the Everett map refitted on the loops with P's dynamics
   taken out; S3 and D3 then share that map;
3. F(z) of Eq. 16-18 is fitted to each P(z).

Gain split. The static maps are fitted on quasi-static loops and carry the
whole static gain; the split of gain between N and P is not identifiable, so
the identified P(z) is normalised to unit DC gain (its fitted DC gain is kept
as the fit figure ``p_dc_gain``) and S1-S3 have P = 1 (identity with unit DC
gain). F(z) therefore inverts dynamics only, as its unity DC gain intends.

Initial conditions on the chirp. The chirp follows the last loop, which ends
slowly at 0 kPa, so the plant starts at rest under the first mapped input
``v0`` (as :func:`~controller.lti.fit_output_error` assumes); the stored
model predicts ``v0 + P(v - v0)``.

Fit figures (``FitFigures`` of :mod:`data_schema.model_file`): on the chirp,
``nrmse = rms(e) / std(theta)`` and ``vaf_percent = 100 (1 - var(e) /
var(theta))`` of the stored model's prediction; ``loops_nrmse`` the same for
the static map on the loops; for S3/D3 ``everett_error_percent`` per loop,
the RMS reconstruction error in percent of the major loop's output range, and
``s3_inverse_error_swap_percent`` / ``s3_inverse_error_exact_percent``, the
inverse-after-forward error of each S3 inverse on the loops
(:func:`controller.preisach.inverse_after_forward_error_percent`). S3 and D3
run the inverse that ``s3_inverse`` names (Section III-C: ``swap``, the
paper's swapped surface, or ``exact``).

Bad data raises :class:`~controller.errors.IdentificationError` whose
message names the segment; nothing half-fitted is returned.
"""
from __future__ import annotations

__all__ = ["FIT_TABLE_COLUMNS", "FitTrace", "IdentificationResult", "SamplingReport", "identify", "nrmse_vaf",
           "MAX_LATE_INTERVAL_PERIODS", "MAX_LATE_INTERVAL_S",
           "MAX_LATE_FRACTION"]

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from data_schema.channels import MODEL_NAMES
from data_schema.model_file import ModelFile
from data_schema.protocol import DEFAULT_S3_INVERSE, S3_INVERSE_METHODS

from .errors import IdentificationError, ModelError
from .hammerstein import HammersteinModel, models_to_file
from .inverse import fit_inverse
from .lti import DiscreteTF
from .preisach import PreisachMap, inverse_after_forward_error_percent
from .refine import PlantFit, refine_hammerstein
from .stability import StabilityReport, law_stability
from .static_maps import StaticMap
from .static_models import fit_static_map, fit_static_maps, loop_smoothing

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_LOOP_NAME = re.compile(r"^loop([1-9][0-9]*)$")

FIT_TABLE_COLUMNS: tuple[str, ...] = (
    "model",
    "static_map",
    "nrmse",
    "vaf_percent",
    "loops_nrmse",
    "everett_error_percent",
    "s3_inverse",
    "s3_inverse_error_swap_percent",
    "s3_inverse_error_exact_percent",
    "p_dc_gain",
    "p_poles",
    "f_dc_gain",
    "sampling",
)

MAX_LATE_INTERVAL_PERIODS = 3.0
"""Largest sample interval (in nominal periods) a calibration recording may have and still be used..."""
MAX_LATE_INTERVAL_S = 0.03
"""...or in seconds, whichever is longer: 3 periods of the paper's 100 Hz loop (Section III-A), so a
faster loop tolerates the same stall of the host (at 1 kHz, 30 periods). What the linear resampling
across a gap costs depends on its duration against the 10 Hz chirp, not on the tick count."""
MAX_LATE_FRACTION = 0.01
"""Largest fraction of intervals that may be irregular (> 1.5 periods) in a usable recording."""


@dataclass(frozen=True)
class SamplingReport:
    """How evenly the calibration was sampled, and what identification did about it.

    A loaded host wakes a tick a few milliseconds late now and then; the
    filters of Sections III-B/C assume even sampling, so a recording with a few
    short irregular intervals (each under :data:`MAX_LATE_INTERVAL_PERIODS`
    periods or :data:`MAX_LATE_INTERVAL_S`, whichever is longer, together under :data:`MAX_LATE_FRACTION` of the intervals) is
    linearly resampled onto the even grid ``k dt`` (the loop's deadlines) from its recorded
    sample times. Beyond that bound the recording is refused.
    """

    dt_s: float
    n_samples: int
    late_intervals: int
    max_interval_s: float

    @property
    def resampled(self) -> bool:
        return self.late_intervals > 0

    def note(self) -> str:
        if not self.resampled:
            return "even"
        return (f"resampled: {self.late_intervals} late interval(s) of {self.n_samples - 1}, "
                f"longest {1000 * self.max_interval_s:.1f} ms (dt {1000 * self.dt_s:.1f} ms)")


def nrmse_vaf(y: np.ndarray, y_hat: np.ndarray) -> tuple[float, float]:
    """``(rms(e) / std(y), 100 (1 - var(e) / var(y)))`` with ``e = y - y_hat``."""
    e = np.asarray(y, dtype=float) - np.asarray(y_hat, dtype=float)
    var_y = float(np.var(y))
    nrmse = float(np.sqrt(np.mean(e**2) / var_y))
    vaf = float(100.0 * (1.0 - np.var(e) / var_y))
    return nrmse, vaf


@dataclass(frozen=True)
class _Span:
    name: str
    i0: int
    i1: int


@dataclass
class FitTrace:
    """Data behind the fit plots: measured loops/chirp and every model's prediction."""

    loop_names: list[str]
    loop_u_kpa: list[np.ndarray]
    loop_theta_deg: list[np.ndarray]
    loop_pred_deg: dict[str, list[np.ndarray]]
    chirp_t_s: np.ndarray
    chirp_u_kpa: np.ndarray
    chirp_theta_deg: np.ndarray
    chirp_pred_deg: dict[str, np.ndarray]


@dataclass
class IdentificationResult:
    """The six identified models with their fit figures and the data to plot them."""

    models: dict[str, HammersteinModel]
    dt_s: float
    u_range_kpa: tuple[float, float]
    trace: FitTrace = field(repr=False)
    sampling: SamplingReport | None = None

    def fit_table(self) -> pd.DataFrame:
        """One row per model, columns :data:`FIT_TABLE_COLUMNS`.

        ``everett_error_percent`` is the worst loop (S3/D3, NaN otherwise);
        ``s3_inverse`` the inverse S3/D3 run (``swap`` | ``exact``, empty otherwise) and
        ``s3_inverse_error_<method>_percent`` what each method costs on the loops (S3/D3,
        NaN otherwise); ``p_poles`` a tuple of the complex poles of P(z) (empty for S models,
        whose P is 1); ``p_dc_gain`` the fitted DC gain before normalisation (a refined D3: the
        least-squares scale of its chirp response onto the angle);
        ``f_dc_gain`` the DC gain of F(z) (NaN for S models).
        """
        rows = []
        for name in MODEL_NAMES:
            m = self.models[name]
            everett = m.fit.get("everett_error_percent")
            rows.append(
                {
                    "model": name,
                    "static_map": m.static.name,
                    "nrmse": m.fit["nrmse"],
                    "vaf_percent": m.fit["vaf_percent"],
                    "loops_nrmse": m.fit["loops_nrmse"],
                    "everett_error_percent": max(everett.values()) if everett else float("nan"),
                    "s3_inverse": m.static.inverse_method if isinstance(m.static, PreisachMap) else "",
                    **{f"s3_inverse_error_{method}_percent": m.fit.get(f"s3_inverse_error_{method}_percent",
                                                                         float("nan"))
                       for method in S3_INVERSE_METHODS},
                    "p_dc_gain": m.fit.get("p_dc_gain", float("nan")),
                    "p_poles": tuple(complex(p) for p in m.plant.poles()) if m.plant is not None else (),
                    "f_dc_gain": m.inverse.dc_gain() if m.inverse is not None else float("nan"),
                    "sampling": self.sampling.note() if self.sampling is not None else "even",
                }
            )
        return pd.DataFrame(rows, columns=list(FIT_TABLE_COLUMNS))

    def to_model_file(self, source_sha256: str, created_at: str | None = None) -> ModelFile:
        """The JSON contract of all six models (``source_sha256``: of the recording)."""
        return models_to_file(
            self.models,
            source_sha256=source_sha256,
            dt_s=self.dt_s,
            u_range_kpa=self.u_range_kpa,
            created_at=created_at,
        )

    def figures(self) -> dict[str, Figure]:
        """Fit plots by file stem: ``fit_loops`` (loops with S1-S3), ``fit_chirp`` (chirp measured vs predicted).

        Nothing is written; the caller saves each as ``<stem>.png`` (``fig.savefig(path)``).
        """
        from .fit_plots import fit_figures  # matplotlib only when plots are wanted

        return fit_figures(self.trace)

    def stability(self, alpha: float, law: str = "dynamic", **kwargs: Any) -> StabilityReport:
        """Stability of assistance ``alpha`` under ``law`` (Eq. 6-8 for its own C), as the runner checks it.

        :func:`controller.stability.law_stability`: lambda from the fit error of the law's
        own model (S3 on the loops for ``static``, D3 on the chirp for the dynamic laws).
        """
        return law_stability(law, alpha, self.models, **kwargs)


def _recording(t_s: Any, u_kpa: Any, theta_deg: Any,
               dt_s: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, SamplingReport]:
    try:
        t = np.asarray(t_s, dtype=float).ravel()
        u = np.asarray(u_kpa, dtype=float).ravel()
        y = np.asarray(theta_deg, dtype=float).ravel()
    except (TypeError, ValueError) as error:
        raise IdentificationError(f"t_s, u_kpa and theta_deg must be numeric arrays ({error})", "recording") from error
    if not t.size == u.size == y.size:
        raise IdentificationError(
            f"t_s, u_kpa and theta_deg differ in length ({t.size}, {u.size}, {y.size})", "recording"
        )
    if t.size < 3:
        raise IdentificationError(f"only {t.size} samples", "recording")
    if not np.all(np.isfinite(t)):
        raise IdentificationError("t_s has non-finite values", "recording")
    dts = np.diff(t)
    if np.any(dts <= 0):
        i = int(np.argmax(dts <= 0))
        raise IdentificationError(f"t_s is not strictly increasing at t = {t[i]:.3f} s", "recording")
    dt = _sample_time(dts, dt_s)
    late = np.flatnonzero(dts > 1.5 * dt)
    report = SamplingReport(dt_s=dt, n_samples=int(t.size), late_intervals=int(late.size),
                            max_interval_s=float(np.max(dts)))
    if late.size:  # the filters assume even sampling: a skipped tick would bias P(z)
        i = int(late[0])
        limit = max(MAX_LATE_INTERVAL_PERIODS, MAX_LATE_INTERVAL_S / dt)  # in periods
        if dts.max() >= (limit - 1e-6) * dt or late.size > MAX_LATE_FRACTION * dts.size:
            raise IdentificationError(
                f"{late.size} gap(s) in the sampling (first: {dts[i]:.4f} s at t = {t[i]:.3f} s, longest "
                f"{dts.max():.4f} s, nominal dt {dt:.4f} s; usable: each under {limit:.4g} periods "
                f"({1e3 * limit * dt:.4g} ms) and under {100 * MAX_LATE_FRACTION:g} % of the samples); "
                "re-record the calibration", "recording")
        t, u, y = _resample_even(t, u, y, dt)
    return t, u, y, report


def _sample_time(dts: np.ndarray, dt_s: float | None) -> float:
    """The recording's nominal sample time: the loop's period when the caller knows it (a real
    clock's median interval is only nearly the period, which over 14 000 samples adds up to
    ticks), else the median interval rounded to 12 significant digits (sample times ``k dt``
    carry floating-point noise in the last digits)."""
    median = float(f"{float(np.median(dts)):.12g}")
    if dt_s is None:
        return median
    if not (math.isfinite(dt_s) and dt_s > 0) or abs(median - dt_s) > 0.1 * dt_s:
        raise IdentificationError(
            f"the recording's median sample interval {median:.6f} s is not the loop's period {dt_s!r} s", "recording")
    return float(dt_s)


def _resample_even(t: np.ndarray, u: np.ndarray, y: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Input and output linearly interpolated from their recorded times onto the loop's deadlines.

    Tick ``k`` was due at ``k dt`` after the loop's start and the recorded time is when it
    woke (never earlier), so the grid is ``k dt`` from the first tick's deadline to the last's;
    the first and last samples stand for their own deadlines when they woke late.
    """
    # a tick wakes at or after its deadline; dt (the median interval) is only nearly the loop's
    # period, so the ends are rounded with a quarter-period margin rather than floored
    k0, k1 = int(np.floor(t[0] / dt + 0.25)), int(np.ceil(t[-1] / dt - 0.25))
    grid = dt * np.arange(k0, k1 + 1)
    return grid, np.interp(grid, t, u), np.interp(grid, t, y)


def _segments(
    segments: Sequence[Mapping[str, Any]], t: np.ndarray, dt: float, n_loops: int | None
) -> tuple[list[_Span], _Span]:
    """Index spans of loop1..loopN and the chirp; checks presence, order, overlap and bounds."""
    found: dict[str, tuple[float, float]] = {}
    for k, seg in enumerate(segments):
        try:
            name = str(seg["name"])
            t0, t1 = float(seg["t_start_s"]), float(seg["t_end_s"])
        except (KeyError, TypeError, ValueError) as error:
            raise IdentificationError(
                f"segment #{k} needs 'name', 't_start_s' and 't_end_s' ({error})", "recording"
            ) from error
        if name != "chirp" and not _LOOP_NAME.match(name):
            continue
        if name in found:
            raise IdentificationError("segment is listed more than once", name)
        if not (np.isfinite(t0) and np.isfinite(t1)) or not t0 < t1:
            raise IdentificationError(f"segment times {t0} .. {t1} s are not an increasing finite span", name)
        found[name] = (t0, t1)
    loop_numbers = sorted(int(_LOOP_NAME.match(n).group(1)) for n in found if n != "chirp")
    expected = n_loops if n_loops is not None else max(loop_numbers + [4])
    for i in range(1, expected + 1):
        if f"loop{i}" not in found:
            raise IdentificationError("segment missing from the recording's segments", f"loop{i}")
    extra = [f"loop{i}" for i in loop_numbers if i > expected]
    if extra:
        raise IdentificationError(f"segment not expected: the calibration has {expected} loops", extra[0])
    if "chirp" not in found:
        raise IdentificationError("segment missing from the recording's segments", "chirp")

    tol = 0.5 * dt
    lo, hi = float(t[0]), float(t[-1]) + dt
    for name, (t0, t1) in found.items():
        if t0 < lo - tol or t1 > hi + tol:
            raise IdentificationError(
                f"segment {t0:.2f} .. {t1:.2f} s lies outside the recording ({lo:.2f} .. {hi:.2f} s)", name
            )
    ordered = sorted(found.items(), key=lambda item: item[1][0])
    for (prev, (_, p1)), (name, (t0, _)) in zip(ordered, ordered[1:], strict=False):
        if t0 < p1 - tol:
            raise IdentificationError(
                f"segment starts at {t0:.2f} s, before {prev} ends ({p1:.2f} s): they overlap", name
            )

    eps = 1e-6 * dt

    def span(name: str) -> _Span:
        t0, t1 = found[name]
        i0 = int(np.searchsorted(t, t0 - eps, side="left"))
        i1 = int(np.searchsorted(t, t1 - eps, side="left"))
        return _Span(name, i0, i1)

    return [span(f"loop{i}") for i in range(1, expected + 1)], span("chirp")


def _check_finite(u: np.ndarray, y: np.ndarray, spans: list[_Span], i_first: int, i_last: int) -> None:
    bad = ~(np.isfinite(u[i_first:i_last]) & np.isfinite(y[i_first:i_last]))
    if not np.any(bad):
        return
    i = i_first + int(np.argmax(bad))
    where = next((s.name for s in spans if s.i0 <= i < s.i1), "recording")
    raise IdentificationError(f"non-finite input or angle (NaN/inf) at sample {i}", where)


def _fit_plant(fit: PlantFit, v: np.ndarray) -> tuple[DiscreteTF, np.ndarray, dict[str, Any]]:
    """The stored P(z) (unit DC gain, :func:`controller.refine.fit_plant`), its chirp prediction, the fit extras.

    P starts at rest under the first mapped input ``v0`` of the chirp, so the
    stored model's chirp prediction is ``v0 + P(v - v0)``.
    """
    v0 = float(v[0])
    pred = v0 + fit.plant.simulate(v - v0)
    extras = {"p_dc_gain": fit.p_dc_gain, "oe_converged": bool(fit.oe.converged), "oe_iterations": int(fit.oe.n_iter)}
    return fit.plant, pred, extras


@dataclass(frozen=True)
class _Cut:
    """The recording cut into its loops and its chirp (index spans into ``u`` and ``y``)."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    dt: float
    loop_spans: list[_Span]
    chirp: _Span

    @property
    def first(self) -> int:
        return min(s.i0 for s in (*self.loop_spans, self.chirp))

    @property
    def last(self) -> int:
        return max(s.i1 for s in (*self.loop_spans, self.chirp))

    def loops(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [(self.u[s.i0 : s.i1], self.y[s.i0 : s.i1]) for s in self.loop_spans]

    def chirp_of(self, signal: np.ndarray) -> np.ndarray:
        return signal[self.chirp.i0 : self.chirp.i1]


@dataclass
class _Pair:
    """S_k and D_k fitted after one static map, with their predictions for the fit plots."""

    static_model: HammersteinModel
    dynamic_model: HammersteinModel
    loop_pred_deg: list[np.ndarray]
    chirp_static_deg: np.ndarray
    chirp_dynamic_deg: np.ndarray


def _static_fit(static: StaticMap, cut: _Cut, loop_pred: list[np.ndarray], chirp_pred: np.ndarray) -> dict[str, Any]:
    """Fit figures of S_k: chirp NRMSE/VAF of the map alone, loops NRMSE, Everett error per loop (S3)."""
    loops = cut.loops()
    loops_nrmse, _ = nrmse_vaf(np.concatenate([lt for _, lt in loops]), np.concatenate(loop_pred))
    nrmse, vaf = nrmse_vaf(cut.chirp_of(cut.y), chirp_pred)
    fit: dict[str, Any] = {"nrmse": nrmse, "vaf_percent": vaf, "loops_nrmse": loops_nrmse}
    if static.name == "preisach":
        major = loops[0][1]
        major_range = float(np.max(major) - np.min(major))
        fit["everett_error_percent"] = {
            s.name: float(100.0 * np.sqrt(np.mean((lt - p) ** 2)) / major_range)
            for s, (_, lt), p in zip(cut.loop_spans, loops, loop_pred, strict=True)
        }
    return fit


def _fit_pair(k: int, static: StaticMap, cut: _Cut) -> _Pair:
    """S_k = the static map alone; D_k = its copy with P(z) and F(z) fitted after it (module docstring).

    The paper's two-step estimate (``static`` from the loops, then P on the chirp) is refined
    for S3/D3 (:func:`controller.refine.refine_hammerstein`: P from the chirp with the static
    part left free, the map refitted after it; S3 and D3 share the refined map). S1 and S2 are
    not refined: their P is the one that goes with their map (a line or polynomial has no
    hysteresis, so its P takes up the loops' width, which the paper's comparison of S1-D3 shows).
    """
    first = cut.first
    spans = [(s.i0 - first, s.i1 - first) for s in cut.loop_spans]
    chirp = (cut.chirp.i0 - first, cut.chirp.i1 - first)
    joint = k == 3
    smoothing = loop_smoothing(cut.loops()) if joint else None  # the first pass's, not tuned anew
    refined = refine_hammerstein(
        cut.u[first : cut.last], cut.y[first : cut.last], spans, chirp, cut.dt, static,
        lambda loops: fit_static_map(f"S{k}", loops, like=static, smoothing=smoothing),
        joint=joint)
    static, v_all = refined.static, refined.v
    loop_pred = [v_all[i0:i1] for i0, i1 in spans]
    vc = v_all[chirp[0] : chirp[1]]
    s_fit = _static_fit(static, cut, loop_pred, vc)
    plant, pred, extras = _fit_plant(refined.fit, vc)
    try:
        inv = fit_inverse(plant)
    except ModelError as error:
        raise IdentificationError(
            f"no inverse F(z) for the P(z) after the {static.name} map: {error}", "chirp"
        ) from error
    d_nrmse, d_vaf = nrmse_vaf(cut.chirp_of(cut.y), pred)
    d_fit = {**s_fit, "nrmse": d_nrmse, "vaf_percent": d_vaf, **extras,
             "inverse_weighted_error": float(inv.weighted_error)}
    return _Pair(
        static_model=HammersteinModel(f"S{k}", static, None, None, s_fit),
        dynamic_model=HammersteinModel(f"D{k}", static.copy(), plant, inv.tf, d_fit),
        loop_pred_deg=loop_pred,
        chirp_static_deg=vc,
        chirp_dynamic_deg=pred,
    )


def _set_s3_inverse(models: Mapping[str, HammersteinModel], s3_inverse: str, loop_u: np.ndarray) -> None:
    """S3 and D3 run the ``s3_inverse`` inverse; their fit figures get each inverse's cost on the loops."""
    measured: list[tuple[dict[str, Any], dict[str, float]]] = []  # D3 usually holds S3's map: measured once
    for model in models.values():
        if not isinstance(model.static, PreisachMap):
            continue
        if model.static.inverse_method != s3_inverse:
            model.static = model.static.with_inverse_method(s3_inverse)
        payload = model.static.to_dict()
        errors = next((e for p, e in measured if p == payload), None)
        if errors is None:
            errors = inverse_after_forward_error_percent(model.static, loop_u)
            measured.append((payload, errors))
        model.fit.update({f"s3_inverse_error_{method}_percent": value for method, value in errors.items()})


def identify(
    t_s: Any,
    u_kpa: Any,
    theta_deg: Any,
    segments: Sequence[Mapping[str, Any]],
    *,
    n_loops: int | None = None,
    dt_s: float | None = None,
    progress: Callable[[str], None] | None = None,
    s3_inverse: str = DEFAULT_S3_INVERSE,
) -> IdentificationResult:
    """Identify S1-S3 and D1-D3 from one calibration recording (Sections III-B, III-C, IV-A).

    ``segments``: ``[{"name": "loop1".."loop4" | "chirp", "t_start_s", "t_end_s"}, ...]``
    (half-open spans in the recording's time base; other names are ignored).
    ``n_loops``: how many loops the calibration ran (default: as many as are
    named, at least 4). ``dt_s``: the loop's period when known (the runner passes it; a
    recording's own median interval is used otherwise). ``progress`` is called with one line
    before each stage (static maps, then each S/D pair). ``s3_inverse``: how S3 and D3 invert
    their Preisach map, ``"swap"`` (the paper's swapped surface, Section III-C) or ``"exact"``
    (:class:`~controller.preisach.PreisachMap`); the fitted parameters are the same either way.
    Raises :class:`IdentificationError` naming the segment, :class:`ModelError` for an unknown
    ``s3_inverse``.
    """
    if s3_inverse not in S3_INVERSE_METHODS:
        raise ModelError(f"identify s3_inverse: must be one of {list(S3_INVERSE_METHODS)}, got {s3_inverse!r}")
    say = progress or (lambda _text: None)
    t, u, y, sampling = _recording(t_s, u_kpa, theta_deg, dt_s)
    dt = sampling.dt_s
    loop_spans, chirp = _segments(segments, t, dt, n_loops)
    cut = _Cut(t, u, y, dt, loop_spans, chirp)
    _check_finite(u, y, [*loop_spans, chirp], cut.first, cut.last)
    loops = cut.loops()
    say("fitting the static maps S1-S3 on the hysteresis loops")
    statics = fit_static_maps(loops)
    pairs = {}
    for k in (1, 2, 3):
        say(f"identifying P(z) and the inverse for S{k}/D{k} ({k} of 3)")
        pairs[k] = _fit_pair(k, statics[f"S{k}"], cut)

    models = {f"S{k}": p.static_model for k, p in pairs.items()} | {f"D{k}": p.dynamic_model for k, p in pairs.items()}
    chirp_pred = {f"S{k}": p.chirp_static_deg for k, p in pairs.items()}
    chirp_pred |= {f"D{k}": p.chirp_dynamic_deg for k, p in pairs.items()}
    trace = FitTrace(
        loop_names=[s.name for s in loop_spans],
        loop_u_kpa=[lu for lu, _ in loops],
        loop_theta_deg=[lt for _, lt in loops],
        loop_pred_deg={f"S{k}": p.loop_pred_deg for k, p in pairs.items()},
        chirp_t_s=cut.chirp_of(t),
        chirp_u_kpa=cut.chirp_of(u),
        chirp_theta_deg=cut.chirp_of(y),
        chirp_pred_deg=chirp_pred,
    )
    loop_u = np.concatenate([lu for lu, _ in loops])
    _set_s3_inverse(models, s3_inverse, loop_u)
    return IdentificationResult(
        models={name: models[name] for name in MODEL_NAMES},
        dt_s=dt,
        u_range_kpa=(float(np.min(loop_u)), float(np.max(loop_u))),
        trace=trace,
        sampling=sampling,
    )
