"""Pre-processing of the concentric calibration loops (Section III-B-1).

The paper: "We then processed the data by histogram filtering the signal,
ensuring endpoint alignment, and enforcing monotonicity in the loading and
unloading curves. After processing the data, we fit each loading and
unloading curve using a smoothing spline with end-point constraints and
uniformly sampled the result". One loop record ``(u_kpa, theta_deg)`` is one
full cycle of the signed input; :func:`preprocess_loop` turns it into a
:class:`LoopBranches` in these steps:

1. Checks: 1-D, equal lengths, at least :data:`MIN_SAMPLES` samples, finite,
   the input reverses, the record is one closed cycle, the output is neither
   flat nor saturated.
2. Outlier (histogram) filtering, :func:`filter_outliers`: residuals of the
   output about a running median; samples in the tails of the residual
   histogram (beyond ``n_mad`` robust standard deviations, MAD-scaled) are
   replaced by the running median.
3. End-point alignment of the record, :func:`align_record_ends`: the record's
   end follows this loop's own extrema, its beginning still follows the
   memory left by what ran before it (the previous loop, or the start state),
   so the output can jump where the cycle closes. When the loops were
   recorded back to back, the next loop's beginning is the true continuation
   of this loop's last branch (up to the next loop's first extreme) and
   replaces the same stretch of this record's beginning; what remains of the
   beginning gets the remaining jump decaying linearly in ``u`` to zero at
   this loop's first extreme, where the Preisach wiping-out property makes
   both curves meet (for a uniform weight density this correction is exact).
4. Split into the unloading (from the input's maximum down to its minimum)
   and loading (minimum back up to maximum) branches at the input's turning
   points, :func:`split_branches`.
5. Per branch: histogram binning on ``u`` (median output per bin), isotonic
   regression (monotone non-decreasing output), a smoothing spline
   (``scipy.interpolate.make_smoothing_spline``, GCV) through the isotonic
   values, sampled on a uniform ``u`` grid. The smoothing parameter the GCV chose
   is kept in :attr:`LoopBranches.smoothing` (recovered from the spline, see
   :func:`smoothing_parameter`); a caller that processes a similar set of loops
   again (the joint refinement, :mod:`controller.refine`) may pass those values
   back (``smoothing`` of :func:`preprocess_loops`) instead of tuning them anew.
6. End-point constraints: both branches are pinned to common end values at
   the loop's extremes (the mean of the two branches' spline values there),
   by a linear correction; then made strictly increasing (cumulative maximum
   plus a tiny ramp, rescaled onto the pinned ends).

Convention: the output increases with the input (flexor pressure flexes the
wrist, Section III-A); loops whose output falls with the input are rejected.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.ndimage import median_filter
from scipy.optimize import isotonic_regression

from .errors import IdentificationError

__all__ = [
    "MIN_SAMPLES",
    "N_POINTS",
    "LoopBranches",
    "filter_outliers",
    "align_record_ends",
    "split_branches",
    "preprocess_loop",
    "preprocess_loops",
    "smoothing_parameter",
]

MIN_SAMPLES = 40
"""Fewest samples a loop record may have (20 per branch)."""

N_POINTS = 101
"""Default number of uniformly spaced points per processed branch."""

_MIN_BRANCH_SAMPLES = 10
_CLOSURE_TOL = 0.1  # |u_end - u_start| allowed, as a fraction of the loop's input span
_CONTINUITY_TOL = 0.05  # output gap allowed between a record and its continuation (fraction of ptp)
_SATURATION_BAND = 1e-3  # fraction of the output's peak-to-peak counted as "at the limit"
_SATURATION_FRACTION = 0.15  # more samples than this at one limit: saturated
_FLAT_NOISE_FACTOR = 6.0  # output range below this many noise standard deviations: flat
_REPAIR_TOL = 0.05  # isotonic residual RMS allowed, as a fraction of the loop's output range
_NOT_CONCENTRIC_TOL = 0.2  # allowed change of a loop's split around 0 vs the major loop



def _end(branch: str, index: int, doc: str) -> property:
    """A read-only float property: the first (``index`` 0) or last (-1) value of the array ``branch``."""
    return property(lambda self: float(getattr(self, branch)[index]), doc=doc)


@dataclass(frozen=True, eq=False)
class LoopBranches:
    """One processed loop: both branches on a common uniform input grid.

    ``u_kpa`` is ``linspace(u_min, u_max, n)``; ``theta_loading_deg`` (input
    rising from the minimum) and ``theta_unloading_deg`` (input falling from
    the maximum) are strictly increasing in ``u`` and share their end values
    (end-point alignment).
    """

    name: str
    u_kpa: np.ndarray
    theta_loading_deg: np.ndarray
    theta_unloading_deg: np.ndarray
    smoothing: tuple[float, float] = (float("nan"), float("nan"))
    """Smoothing-spline parameters (loading, unloading) used in step 5 (NaN: not recorded)."""

    u_min_kpa = _end("u_kpa", 0, "The loop's input minimum.")
    u_max_kpa = _end("u_kpa", -1, "The loop's input maximum.")
    theta_at_min_deg = _end("theta_loading_deg", 0, "Output at the input minimum (both branches share it).")
    theta_at_max_deg = _end("theta_loading_deg", -1, "Output at the input maximum (both branches share it).")


def _as_record(u_kpa: object, theta_deg: object, name: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        u = np.asarray(u_kpa, dtype=float)
        y = np.asarray(theta_deg, dtype=float)
    except (TypeError, ValueError) as error:
        raise IdentificationError(f"input and output must be numeric arrays ({error})", segment=name) from error
    if u.ndim != 1 or y.ndim != 1:
        raise IdentificationError(f"input and output must be 1-D, got shapes {u.shape} and {y.shape}", segment=name)
    if u.size != y.size:
        raise IdentificationError(f"input has {u.size} samples but output has {y.size}", segment=name)
    if u.size < MIN_SAMPLES:
        raise IdentificationError(f"too few samples: {u.size} (need at least {MIN_SAMPLES})", segment=name)
    for label, arr in (("input", u), ("output", y)):
        bad = ~np.isfinite(arr)
        if bad.any():
            raise IdentificationError(
                f"{label} has {int(bad.sum())} NaN/inf samples (first at index {int(np.argmax(bad))})", segment=name
            )
    return u, y


def filter_outliers(theta_deg: np.ndarray, window: int = 11, n_mad: float = 4.0) -> np.ndarray:
    """Histogram (outlier) filter of Section III-B-1; returns a cleaned copy.

    Residuals ``r = theta - median_window(theta)`` are histogrammed by their
    robust spread ``sigma = 1.4826 MAD(r)``; samples with ``|r| > n_mad sigma``
    (at least 0.5 % of the output's peak-to-peak, so a noise-free record is
    left alone) are replaced by the running median.
    """
    y = np.asarray(theta_deg, dtype=float)
    med = median_filter(y, size=window, mode="nearest")
    r = y - med
    sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    threshold = max(n_mad * sigma, 0.005 * float(np.ptp(y)))
    out = y.copy()
    bad = np.abs(r) > threshold
    out[bad] = med[bad]
    return out


def _noise_sigma(y: np.ndarray) -> float:
    d = np.diff(y)
    return 1.4826 * float(np.median(np.abs(d - np.median(d)))) / np.sqrt(2.0)


def _turning_points(u: np.ndarray, name: str) -> tuple[int, int]:
    n = u.size
    i_max, i_min = int(np.argmax(u)), int(np.argmin(u))
    span = float(u[i_max] - u[i_min])
    if span <= 0.0:
        raise IdentificationError("input never reverses: it is constant", segment=name)
    p_min = (i_min - i_max) % n  # samples from the maximum to the minimum, cyclically
    shortest = min(p_min, n - p_min)
    if shortest < max(3, n // 50):
        raise IdentificationError(
            f"input never reverses: it runs from {u[0]:.4g} to {u[-1]:.4g} kPa without a full cycle", segment=name
        )
    if abs(float(u[-1] - u[0])) > _CLOSURE_TOL * span:
        raise IdentificationError(
            f"record is not one closed cycle of the input: starts at {u[0]:.4g} kPa, ends at {u[-1]:.4g} kPa",
            segment=name,
        )
    if shortest < _MIN_BRANCH_SAMPLES:
        raise IdentificationError(
            f"too few samples on one branch: {shortest} (need at least {_MIN_BRANCH_SAMPLES})", segment=name
        )
    return i_max, i_min


def _check_output(y: np.ndarray, name: str) -> None:
    ptp = float(np.ptp(y))
    sigma = _noise_sigma(y)
    lo, hi = np.percentile(y, [5.0, 95.0])
    if ptp <= 1e-9 * (1.0 + float(np.max(np.abs(y)))) or (hi - lo) < _FLAT_NOISE_FACTOR * sigma:
        raise IdentificationError(
            f"output is flat: it varies by {hi - lo:.3g} deg (5-95 %) against a noise of {sigma:.3g} deg",
            segment=name,
        )
    band = _SATURATION_BAND * ptp
    for label, limit, count in (
        ("maximum", float(np.max(y)), int(np.sum(y >= np.max(y) - band))),
        ("minimum", float(np.min(y)), int(np.sum(y <= np.min(y) + band))),
    ):
        if count > _SATURATION_FRACTION * y.size:
            raise IdentificationError(
                f"output is saturated at its {label} {limit:.4g} deg for {100.0 * count / y.size:.0f} % of the loop",
                segment=name,
            )


def align_record_ends(
    u_kpa: np.ndarray,
    theta_deg: np.ndarray,
    i_max: int,
    i_min: int,
    continuation: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """End-point alignment where the record's cycle closes (step 3 of the module docstring).

    Returns the cycle as one sequence ``(u, theta)`` that starts at the first
    extreme ``u_ext`` the record reaches and closes back onto it. The record's
    beginning (before ``u_ext``) still follows the memory of what ran before.

    - With ``continuation`` (the samples recorded right after this record, up
      to their first extreme ``u_c``: the next loop's start, which continues
      this loop's last branch): the beginning is replaced by the continuation
      up to ``u_c``, and the rest of the beginning (``u_c .. u_ext``) gets the
      jump at ``u_c`` decaying linearly in ``u`` to 0 at ``u_ext``. Used when the
      continuation starts where the record ends (input within 10 % of the
      loop's span, output within 5 % of its range or 8 noise standard
      deviations) and stops short of ``u_ext``.
    - Otherwise the jump between the output extrapolated from the record's
      last samples and from its first ones (straight lines over up to 10
      samples) is added to the beginning with weight ``(u_ext - u) / (u_ext - u_0)``.
    """
    u = np.asarray(u_kpa, dtype=float)
    y = np.asarray(theta_deg, dtype=float)
    n = u.size
    first = min(i_max, i_min)
    if first == 0:
        return u.copy(), y.copy()
    head_u, head_y = u[:first], y[:first].copy()
    u_ext, u0 = float(u[first]), float(u[0])
    span = float(u[i_max] - u[i_min])
    d = 1.0 if u_ext > u0 else -1.0
    k_end = max(2, min(10, n // 20))
    end_fit = np.polyfit(np.arange(n - k_end, n, dtype=float), y[n - k_end :], 1)
    usable = False
    if continuation is not None:
        cu, cy = (np.asarray(a, dtype=float) for a in continuation)
        if cu.size >= 3 and cu.size == cy.size:
            u_c = float(cu[-1])
            k = max(2, min(10, cu.size))
            c_start = float(np.polyval(np.polyfit(np.arange(k, dtype=float), cy[:k], 1), 0.0))
            gap = abs(c_start - float(np.polyval(end_fit, float(n))))
            usable = (
                abs(float(cu[0]) - float(u[-1])) <= _CLOSURE_TOL * span
                and gap <= max(_CONTINUITY_TOL * float(np.ptp(y)), 8.0 * _noise_sigma(y))
                and d * (u_c - u0) > 0.0
                and d * (u_ext - u_c) > 0.0
            )
    if usable:
        tail_u, tail_y = cu[-k:], cy[-k:]
        if np.ptp(tail_u) > 1e-9 * span:  # near its extreme: a line in u, not in time
            c_end = float(np.polyval(np.polyfit(tail_u, tail_y, 1), u_c))
        else:
            c_end = float(np.mean(tail_y))
        near = np.argsort(np.abs(head_u - u_c))[: max(2, min(10, head_u.size))]
        if np.ptp(head_u[near]) > 0.0:
            head_at_c = float(np.polyval(np.polyfit(head_u[near], head_y[near], 1), u_c))
        else:
            head_at_c = float(np.mean(head_y[near]))
        keep = d * (head_u - u_c) > 0.0
        w = np.clip((u_ext - head_u[keep]) / (u_ext - u_c), 0.0, 1.0)
        new_u = np.r_[cu, head_u[keep]]
        new_y = np.r_[cy, head_y[keep] + (c_end - head_at_c) * w]
    else:
        k = max(2, min(10, first, n // 20))
        start_fit = np.polyfit(np.arange(k, dtype=float), y[:k], 1)
        delta = float(np.polyval(end_fit, float(n)) - np.polyval(start_fit, 0.0))
        if abs(u_ext - u0) > 1e-12 * (1.0 + abs(u_ext)):
            head_y += delta * np.clip((u_ext - head_u) / (u_ext - u0), 0.0, 1.0)
        new_u, new_y = head_u, head_y
    return np.r_[u[first:], new_u], np.r_[y[first:], new_y]


def split_branches(
    u_kpa: np.ndarray, theta_deg: np.ndarray, i_max: int, i_min: int
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Split one closed cycle at the input's turning points (cyclically).

    Returns ``((u_loading, theta_loading), (u_unloading, theta_unloading))``:
    unloading runs from the sample at the maximum to the one at the minimum,
    loading from the minimum back to the maximum (the maximum's sample closes it).
    """
    u = np.asarray(u_kpa, dtype=float)
    y = np.asarray(theta_deg, dtype=float)
    n = u.size
    order = np.r_[i_max:n, 0:i_max]
    p_min = (i_min - i_max) % n
    down = order[: p_min + 1]
    up = np.r_[order[p_min:], i_max]
    return (u[up], y[up]), (u[down], y[down])


def smoothing_parameter(spline: object, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> float:
    """The ``lam`` of a cubic smoothing spline through ``(x, y)`` with weights ``w``
    (``make_smoothing_spline``: minimises ``sum w (y - f)^2 + lam int f''^2``), recovered from the fit.

    The minimiser is a natural cubic spline whose third derivative jumps at each knot by
    ``w_i (y_i - f(x_i)) / lam`` (0 beyond the ends); ``lam`` is the least-squares ratio of the
    weighted residuals to those jumps. NaN when the spline interpolates (no residual).
    """
    x = np.asarray(x, dtype=float)
    d3 = spline.derivative(3)(0.5 * (x[1:] + x[:-1]))  # type: ignore[attr-defined]
    jump = np.r_[d3[0], np.diff(d3), -d3[-1]]
    wr = np.asarray(w, dtype=float) * (np.asarray(y, dtype=float) - spline(x))  # type: ignore[operator]
    den = float(np.dot(wr, jump))
    lam = float(np.dot(wr, wr)) / den if den != 0.0 else float("nan")
    return lam if np.isfinite(lam) and lam > 0.0 else float("nan")


def _branch_curve(
    u_b: np.ndarray, y_b: np.ndarray, u_grid: np.ndarray, y_range: float, name: str, branch: str,
    lam: float | None = None,
) -> tuple[np.ndarray, float]:
    """Binning, isotonic regression and smoothing spline of one branch (steps 5).

    ``lam``: the spline's smoothing parameter (default: chosen by GCV). Returns the curve on
    ``u_grid`` and the parameter used."""
    n_bins = int(np.clip(u_b.size // 8, 5, 60))
    edges = np.linspace(u_grid[0], u_grid[-1], n_bins + 1)
    idx = np.clip(np.searchsorted(edges, u_b, side="right") - 1, 0, n_bins - 1)
    xs, ys, ws = [], [], []
    for b in range(n_bins):
        sel = idx == b
        if sel.any():
            xs.append(float(np.mean(u_b[sel])))
            ys.append(float(np.median(y_b[sel])))
            ws.append(float(sel.sum()))
    x, yb, w = np.array(xs), np.array(ys), np.array(ws)
    if x.size < 5:
        raise IdentificationError(f"{branch} branch covers too few input levels ({x.size} bins)", segment=name)
    iso = isotonic_regression(yb, weights=w, increasing=True).x
    resid = float(np.sqrt(np.sum(w * (yb - iso) ** 2) / np.sum(w)))
    if resid > _REPAIR_TOL * y_range:
        raise IdentificationError(
            f"{branch} branch is not monotone and cannot be repaired: the monotone fit misses it by "
            f"{resid:.3g} deg RMS ({100.0 * resid / y_range:.0f} % of the loop's output range)",
            segment=name,
        )
    if lam is None or not np.isfinite(lam):
        spline = make_smoothing_spline(x, iso, w=w)
        lam = smoothing_parameter(spline, x, iso, w)
    else:
        spline = make_smoothing_spline(x, iso, w=w, lam=lam)
    return np.asarray(spline(u_grid), dtype=float), lam


def _pin_increasing(y: np.ndarray, y_lo: float, y_hi: float) -> np.ndarray:
    """End-point constraints and strict monotonicity (step 6)."""
    s = np.linspace(0.0, 1.0, y.size)
    y = y + (y_lo - y[0]) * (1.0 - s) + (y_hi - y[-1]) * s
    y = np.maximum.accumulate(y) + 1e-9 * (y_hi - y_lo) * s
    return y_lo + (y - y[0]) * ((y_hi - y_lo) / (y[-1] - y[0]))


@dataclass(frozen=True, eq=False)
class _Record:
    name: str
    u: np.ndarray
    y: np.ndarray
    i_max: int
    i_min: int

    def head(self) -> tuple[np.ndarray, np.ndarray]:
        """Samples up to the first extreme: the continuation of the previous record's last branch."""
        first = min(self.i_max, self.i_min)
        return self.u[: first + 1], self.y[: first + 1]


def _prepare(u_kpa: object, theta_deg: object, name: str) -> _Record:
    """Steps 1-2: checks and outlier filtering."""
    u, y = _as_record(u_kpa, theta_deg, name)
    i_max, i_min = _turning_points(u, name)
    _check_output(y, name)
    slope = float(np.polyfit(u, y, 1)[0])
    if not slope > 0.0:
        raise IdentificationError(
            f"output does not increase with the input (least-squares slope {slope:.3g} deg/kPa)", segment=name
        )
    return _Record(name, u, filter_outliers(y), i_max, i_min)


def _process(rec: _Record, n_points: int, continuation: tuple[np.ndarray, np.ndarray] | None,
             smoothing: tuple[float, float] | None = None) -> LoopBranches:
    """Steps 3-6 (``smoothing``: the branches' spline parameters, default GCV)."""
    name = rec.name
    seq_u, seq_y = align_record_ends(rec.u, rec.y, rec.i_max, rec.i_min, continuation)
    (u_up, y_up), (u_down, y_down) = split_branches(seq_u, seq_y, int(np.argmax(seq_u)), int(np.argmin(seq_u)))
    y_range = float(np.percentile(rec.y, 99.0) - np.percentile(rec.y, 1.0))
    grid = np.linspace(float(rec.u[rec.i_min]), float(rec.u[rec.i_max]), n_points)
    lam_up, lam_down = smoothing if smoothing is not None else (None, None)
    curve_up, lam_up = _branch_curve(u_up, y_up, grid, y_range, name, "loading", lam_up)
    curve_down, lam_down = _branch_curve(u_down, y_down, grid, y_range, name, "unloading", lam_down)
    y_lo = 0.5 * float(curve_up[0] + curve_down[0])
    y_hi = 0.5 * float(curve_up[-1] + curve_down[-1])
    if not y_hi > y_lo:
        raise IdentificationError(
            f"output does not increase with the input: {y_lo:.4g} deg at {grid[0]:.4g} kPa, "
            f"{y_hi:.4g} deg at {grid[-1]:.4g} kPa",
            segment=name,
        )
    return LoopBranches(
        name=name,
        u_kpa=grid,
        theta_loading_deg=_pin_increasing(curve_up, y_lo, y_hi),
        theta_unloading_deg=_pin_increasing(curve_down, y_lo, y_hi),
        smoothing=(float(lam_up), float(lam_down)),
    )


def preprocess_loop(
    u_kpa: object,
    theta_deg: object,
    name: str = "loop1",
    n_points: int = N_POINTS,
    continuation: tuple[object, object] | None = None,
) -> LoopBranches:
    """Pre-process one calibration loop (Section III-B-1, steps 1-6 of the module docstring).

    ``continuation``: the samples recorded right after this loop up to their
    first extreme (see :func:`align_record_ends`); :func:`preprocess_loops`
    passes the next loop's beginning. Raises :class:`IdentificationError`
    naming ``name`` when the record is unusable (too few samples, NaN/inf, no
    input reversal, not one closed cycle, flat or saturated output, falling
    output, unrepairable branch).
    """
    if n_points < 5:
        raise IdentificationError(f"n_points must be at least 5, got {n_points}", segment=name)
    cont = None
    if continuation is not None:
        cont = (np.asarray(continuation[0], dtype=float), np.asarray(continuation[1], dtype=float))
    return _process(_prepare(u_kpa, theta_deg, name), n_points, cont)


def preprocess_loops(
    loops: Sequence[tuple[object, object]], n_points: int = N_POINTS,
    smoothing: Sequence[tuple[float, float]] | None = None,
) -> list[LoopBranches]:
    """Pre-process concentric loops ``[(u_kpa, theta_deg), ...]``, major loop first.

    ``smoothing``: per loop, the (loading, unloading) smoothing-spline parameters to use
    instead of choosing them by GCV (e.g. the :attr:`LoopBranches.smoothing` of an earlier
    pass over similar loops; a NaN entry is chosen by GCV). Default: all by GCV.

    Loop ``i`` (1-based) is named ``"loop<i>"``. Beyond :func:`preprocess_loop`,
    checks that there are at least two loops and that they are concentric:
    each input range contains 0 kPa, lies strictly inside the previous one
    (amplitudes strictly decreasing on both sides), splits around 0 like the
    major loop (fraction on the flexor side within 0.2), and its output range
    lies strictly inside the previous loop's.
    """
    if isinstance(loops, (str, bytes)) or not isinstance(loops, Sequence):
        raise IdentificationError("loops must be a sequence of (u_kpa, theta_deg) pairs", segment="loops")
    if len(loops) < 2:
        raise IdentificationError(f"need at least 2 concentric loops, got {len(loops)}", segment="loops")
    if n_points < 5:
        raise IdentificationError(f"n_points must be at least 5, got {n_points}", segment="loops")
    if smoothing is not None and len(smoothing) != len(loops):
        raise IdentificationError(
            f"smoothing has {len(smoothing)} entries for {len(loops)} loops", segment="loops")
    records: list[_Record] = []
    for i, pair in enumerate(loops):
        name = f"loop{i + 1}"
        try:
            u_i, y_i = pair
        except (TypeError, ValueError) as error:
            raise IdentificationError("expected a pair (u_kpa, theta_deg)", segment=name) from error
        records.append(_prepare(u_i, y_i, name))
    out: list[LoopBranches] = []
    for i, rec in enumerate(records):
        name = rec.name
        lams = None if smoothing is None else (float(smoothing[i][0]), float(smoothing[i][1]))
        b = _process(rec, n_points, records[i + 1].head() if i + 1 < len(records) else None, lams)
        lo, hi = b.u_min_kpa, b.u_max_kpa
        if not lo < 0.0 < hi:
            raise IdentificationError(
                f"not concentric: input range [{lo:.4g}, {hi:.4g}] kPa is not centred on 0 kPa", segment=name
            )
        if out:
            prev = out[-1]
            if not (prev.u_min_kpa < lo and hi < prev.u_max_kpa):
                raise IdentificationError(
                    f"not nested: input range [{lo:.4g}, {hi:.4g}] kPa is not strictly inside "
                    f"{prev.name}'s [{prev.u_min_kpa:.4g}, {prev.u_max_kpa:.4g}] kPa (amplitudes must decrease)",
                    segment=name,
                )
            split, split0 = hi / (hi - lo), out[0].u_max_kpa / (out[0].u_max_kpa - out[0].u_min_kpa)
            if abs(split - split0) > _NOT_CONCENTRIC_TOL:
                raise IdentificationError(
                    f"not concentric: {100 * split:.0f} % of its input range is on the flexor side, "
                    f"{100 * split0:.0f} % for loop1",
                    segment=name,
                )
            if not (prev.theta_at_min_deg < b.theta_at_min_deg and b.theta_at_max_deg < prev.theta_at_max_deg):
                raise IdentificationError(
                    f"not nested: output range [{b.theta_at_min_deg:.4g}, {b.theta_at_max_deg:.4g}] deg is not "
                    f"strictly inside {prev.name}'s [{prev.theta_at_min_deg:.4g}, {prev.theta_at_max_deg:.4g}] deg",
                    segment=name,
                )
        out.append(b)
    return out
