"""Preisach hysteresis through the Everett map: static map S3 (Sections III-B-1, III-C, IV-A).

The Everett map and its prediction/solve live in :mod:`controller.everett`.

Everett surface from concentric loops (the paper's "Everett contour").
A loop between the input extremes ``m_i < 0 < M_i`` gives, by the prediction formula
of :mod:`controller.everett`, ``E(M_i, b) = y(M_i) - y_unloading(b)`` along the row ``alpha = M_i``
and ``E(a, m_i) = y_loading(a) - y(m_i)`` along the column ``beta = m_i``:
an L-shaped contour from the diagonal point ``(m_i, m_i)`` to the corner
``(M_i, m_i)`` and on to ``(M_i, M_i)``. Nested loops give nested L's;
the diagonal is ``E = 0``. The triangle is filled by linear interpolation
between neighbouring contours (the paper: "We linearly interpolated between
the points on the Everett contour"): a grid node ``(a, b)`` lies on exactly
one intermediate L whose corner moves linearly from one measured corner to
the next (``a`` between ``M_{i+1}`` and ``M_i`` on a row, ``b`` between
``m_i`` and ``m_{i+1}`` on a column; the innermost loop shrinks onto the
loops' centre, extrapolated from the two innermost corners); its value is
the same linear blend of the two measured contours at the same position
along the contour (coordinate 0..1 from ``(m, m)`` via the corner (0.5) to
``(M, M)``). Between grid nodes the surface is bilinear, extended
antisymmetrically across the diagonal so the diagonal cells interpolate
linearly onto ``E = 0``.

The filled surface is made monotone (non-decreasing in ``alpha``,
non-increasing in ``beta``, by running maxima), then given a slope floor: a
reversible part ``0.002 E_max (alpha - beta) / (x_hi - x_lo)`` is added and
the surface divided by 1.002, so the major loop's height is kept and no
value moves by more than 0.2 % of the output range. Every branch is then
strictly increasing with a slope of at least 0.2 % of the mean, and the map
is invertible, well conditioned, from any memory (step-like data, e.g. a
coarse relay system or a dead band, would otherwise leave flat pieces).

Inverse (Section III-C). The paper swaps input and output: the processed
loops, read as ``u(theta)`` on a uniform output grid, give a second Everett
surface (output -> input), built the same way; :class:`PreisachMap` keeps it
as ``inverse_map`` (``inverse_method="swap"``). With ``inverse_method="exact"``
(the default of a map built here) :meth:`PreisachMap.inverse` instead solves the
forward surface on its own copy of the memory (:meth:`EverettMap.solve`),
which is the exact inverse of the identified forward map for every input
history; the swapped surface agrees with it along the calibration loops
only (see :class:`PreisachMap`). Forward and inverse keep their own memory.
A protocol chooses the method (``controller.s3_inverse``);
:func:`inverse_after_forward_error_percent` measures what each costs on the
calibration loops.

Start state (``reset``): the memory the calibration leaves. The forward map
is driven from negative saturation through the loops' extrema, major loop
first (``M_1, m_1, M_2, m_2, ...``), then to 0 kPa: a coarse AC
demagnetisation made of measured reversal points only (every Everett value
it uses lies on a measured contour). The inverse side starts from the same
state: the exact inverse replays the same inputs, the swapped map the
forward map's outputs along them.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from data_schema.protocol import DEFAULT_S3_INVERSE, S3_INVERSE_METHODS

from .calibration_loops import N_POINTS, LoopBranches, preprocess_loops
from .errors import IdentificationError, ModelError
from .everett import EverettMap
from .static_maps import StaticMap

__all__ = [
    "N_GRID",
    "EverettMap",
    "PreisachMap",
    "fit_everett",
    "inverse_after_forward_error_percent",
    "preisach_from_branches",
]

N_GRID = 101
"""Default number of grid nodes per axis of an Everett surface."""

_NAN = float("nan")
_MIN_SLOPE_FRACTION = 2e-3  # reversible part added to the surface: every branch strictly increasing


class PreisachMap(StaticMap):
    """S3 (Section IV-A): the forward Everett map ``u -> theta`` and the swapped one ``theta -> u``.

    ``forward`` is identified from the loops, ``inverse`` from the same loops
    with input and output swapped (Section III-C). ``inverse_method`` says how
    :meth:`inverse` works, each way with its own memory:

    - ``"exact"``: :meth:`EverettMap.solve` on a private copy of the
      forward map, i.e. the exact inverse of the identified forward map for
      any input history, so ``inverse(forward(u))`` returns ``u``.
    - ``"swap"``: the paper's swapped surface through :meth:`EverettMap.predict`.
      It agrees with the forward map along the calibration loops, but the
      inverse of a Preisach operator is not a Preisach operator: a forward
      minor loop's output height depends only on its input extremes, while
      the swapped map makes a loop's input width depend only on its output
      extremes, and both cannot hold at every level. Away from the
      calibration loops the two directions therefore disagree (several % of
      the input range for strong hysteresis).

    :meth:`inverse` is clipped to ``u_range_kpa``; ``theta_range_deg`` is the
    forward map's output range.
    """

    name = "preisach"
    INVERSE_METHODS: ClassVar[tuple[str, ...]] = S3_INVERSE_METHODS

    def __init__(self, forward: EverettMap, inverse: EverettMap, inverse_method: str = DEFAULT_S3_INVERSE) -> None:
        if not isinstance(forward, EverettMap) or not isinstance(inverse, EverettMap):
            raise ModelError("Preisach map: forward and inverse must be EverettMap instances")
        if inverse_method not in self.INVERSE_METHODS:
            raise ModelError(
                f"Preisach map: inverse_method must be one of {list(self.INVERSE_METHODS)}, got {inverse_method!r}"
            )
        self.forward_map = forward
        self.inverse_map = inverse
        self.inverse_method = inverse_method
        self.u_range_kpa = (forward.x_lo, forward.x_hi)
        self.theta_range_deg = (forward.y_min, forward.y_max)
        self._u_lo, self._u_hi = forward.x_lo, forward.x_hi
        self._fwd = forward.predict
        self._solver = forward.copy() if inverse_method == "exact" else None
        self._inv = self._solver.solve if self._solver is not None else inverse.predict

    def forward(self, u_kpa: float) -> float:
        """theta = N(u) through the forward Everett map (memory updated)."""
        return self._fwd(u_kpa)

    def inverse(self, theta_deg: float) -> float:
        """u = N^-1(theta) with the inverse's own memory, clipped to ``u_range_kpa``."""
        u = self._inv(theta_deg)
        if u < self._u_lo:
            return self._u_lo
        if u > self._u_hi:
            return self._u_hi
        return u

    def reset(self) -> None:
        """All memories back to the start state (see the module docstring)."""
        self.forward_map.reset()
        self.inverse_map.reset()
        if self._solver is not None:
            self._solver.reset()

    def with_inverse_method(self, inverse_method: str) -> PreisachMap:
        """The same two surfaces inverted by ``inverse_method``, with fresh memories (start state)."""
        return PreisachMap(self.forward_map.copy(), self.inverse_map.copy(), inverse_method)

    def to_dict(self) -> dict[str, Any]:
        return {
            "type": self.name,
            "inverse_method": self.inverse_method,
            "forward": self.forward_map.to_dict(),
            "inverse": self.inverse_map.to_dict(),
        }

    @classmethod
    def _from_dict(cls, d: Mapping[str, Any]) -> PreisachMap:
        keys = {"type", "inverse_method", "forward", "inverse"}
        if set(d) != keys:
            raise ModelError(f"preisach map: expected keys {sorted(keys)}, got {sorted(d)}")
        return cls(EverettMap.from_dict(d["forward"]), EverettMap.from_dict(d["inverse"]), d["inverse_method"])


@dataclass(frozen=True)
class _Contour:
    """One measured L-contour: input extremes and Everett values along it (coordinate 0..1)."""

    lo: float
    hi: float
    s: np.ndarray
    e: np.ndarray


def _contour(lo: float, hi: float, col: np.ndarray, row: np.ndarray) -> _Contour:
    """``col``: E(a, lo) for a = linspace(lo, hi, k); ``row``: E(hi, b) for b = linspace(lo, hi, k)."""
    t = np.linspace(0.0, 1.0, col.size)
    corner = 0.5 * float(col[-1] + row[0])
    e = np.r_[col[:-1], corner, row[1:]]
    e[0] = 0.0
    e[-1] = 0.0
    return _Contour(lo, hi, np.r_[0.5 * t[:-1], 0.5, 0.5 + 0.5 * t[1:]], e)


def _centre(contours: list[_Contour]) -> float:
    """Point the innermost loop shrinks onto: its corner path extrapolated to zero width."""
    a, b = contours[-2], contours[-1]
    width_a, width_b = a.hi - a.lo, b.hi - b.lo
    c = b.hi - width_b * (a.hi - b.hi) / (width_a - width_b)
    margin = 0.05 * width_b
    return min(max(c, b.lo + margin), b.hi - margin)


def _everett_grid(contours: list[_Contour], n_grid: int) -> np.ndarray:
    """Fill the Everett triangle by linear interpolation between nested contours (module docstring)."""
    n = len(contours)
    centre = _centre(contours)
    x = np.linspace(contours[0].lo, contours[0].hi, n_grid)
    alpha, beta = np.meshgrid(x, x, indexing="ij")
    levels = np.arange(n + 1, dtype=float)  # 0: centre, n: outermost loop
    his = np.array([centre] + [c.hi for c in reversed(contours)])
    los = np.array([centre] + [c.lo for c in reversed(contours)])
    lam_a = np.interp(alpha, his, levels, left=0.0)
    lam_b = np.interp(beta, los[::-1], levels[::-1], right=0.0)
    lam = np.maximum(lam_a, lam_b)
    k = np.clip(np.floor(lam), 0, n - 1).astype(int)
    w = lam - k
    c_hi = np.interp(lam, levels, his)
    c_lo = np.interp(lam, levels, los)
    width = c_hi - c_lo
    safe = np.where(width > 0.0, width, 1.0)
    s = np.where(lam_a >= lam_b, 0.5 + 0.5 * (beta - c_lo) / safe, 0.5 * (alpha - c_lo) / safe)
    s = np.clip(s, 0.0, 1.0)
    values = np.zeros((n + 1, n_grid, n_grid))
    for level in range(1, n + 1):
        c = contours[n - level]
        values[level] = np.interp(s, c.s, c.e)
    inner = np.take_along_axis(values, k[None], axis=0)[0]
    outer = np.take_along_axis(values, (k + 1)[None], axis=0)[0]
    e = (1.0 - w) * inner + w * outer
    e[width <= 0.0] = 0.0
    e = np.maximum(np.tril(e), 0.0)
    e = np.maximum.accumulate(e, axis=0)  # non-decreasing in alpha down each column
    e = np.maximum.accumulate(e[:, ::-1], axis=1)[:, ::-1]  # non-increasing in beta along each row
    i, j = np.indices(e.shape)
    ramp = _MIN_SLOPE_FRACTION * float(e.max()) * (i - j) / (n_grid - 1)
    e = np.tril(e + ramp) / (1.0 + _MIN_SLOPE_FRACTION)  # slope floor, major loop height kept
    np.fill_diagonal(e, 0.0)
    return e


def preisach_from_branches(branches: Sequence[LoopBranches], n_grid: int = N_GRID,
                           inverse_method: str = DEFAULT_S3_INVERSE) -> PreisachMap:
    """S3 from pre-processed concentric loops (major first), see the module docstring.

    Forward contours use ``theta(u)`` of each loop; the inverse contours the
    same branches read as ``u(theta)`` on a uniform output grid (swapping
    input and output, Section III-C). Both surfaces are always built;
    ``inverse_method`` says which way :meth:`PreisachMap.inverse` works.
    """
    if len(branches) < 2:
        raise IdentificationError(f"need at least 2 concentric loops, got {len(branches)}", segment="loops")
    if n_grid < 3:
        raise IdentificationError(f"n_grid must be at least 3, got {n_grid}", segment="loops")
    fwd_contours, inv_contours = [], []
    for b in branches:
        u = b.u_kpa
        lo, hi = b.u_min_kpa, b.u_max_kpa
        y_lo, y_hi = b.theta_at_min_deg, b.theta_at_max_deg
        fwd_contours.append(_contour(lo, hi, b.theta_loading_deg - y_lo, y_hi - b.theta_unloading_deg))
        theta = np.linspace(y_lo, y_hi, u.size)
        u_up = np.interp(theta, b.theta_loading_deg, u)
        u_down = np.interp(theta, b.theta_unloading_deg, u)
        inv_contours.append(_contour(y_lo, y_hi, u_up - lo, hi - u_down))
    major = branches[0]
    start = [v for b in branches for v in (b.u_max_kpa, b.u_min_kpa)] + [0.0]
    forward = EverettMap(major.u_min_kpa, major.u_max_kpa, _everett_grid(fwd_contours, n_grid),
                         major.theta_at_min_deg)
    theta_start = forward.predict_array(start).tolist()
    forward = EverettMap(forward.x_lo, forward.x_hi, forward.everett, forward.y_min, start)
    inverse = EverettMap(major.theta_at_min_deg, major.theta_at_max_deg, _everett_grid(inv_contours, n_grid),
                         major.u_min_kpa, theta_start)
    return PreisachMap(forward, inverse, inverse_method)


def fit_everett(
    loops: Sequence[tuple[Any, Any]], n_grid: int = N_GRID, n_points: int = N_POINTS,
    inverse_method: str = DEFAULT_S3_INVERSE,
) -> PreisachMap:
    """S3 from raw concentric loops ``[(u_kpa, theta_deg), ...]`` (loop1 = major .. loopN).

    Pre-processing as :func:`controller.calibration_loops.preprocess_loops`, then
    :func:`preisach_from_branches`. Raises :class:`IdentificationError`
    naming the offending loop.
    """
    return preisach_from_branches(preprocess_loops(loops, n_points), n_grid, inverse_method)


def inverse_after_forward_error_percent(s3: PreisachMap, u_kpa: Any) -> dict[str, float]:
    """What each S3 inverse (Section III-C) costs: RMS of ``inverse(forward(u)) - u`` per method, in %.

    ``u_kpa`` (the calibration loops, in order) is run through the forward map
    and the resulting angles through the inverse, each from the start state
    (:meth:`PreisachMap.reset`) with its own memory, once for every method of
    :data:`PreisachMap.INVERSE_METHODS`. The error is the RMS difference from
    ``u`` (clamped to the map's input range, as the forward map clamps it), in
    percent of that range. ``exact`` inverts the forward map itself and returns
    ``u`` up to its solver's tolerance; ``swap`` runs the swapped surface, which
    agrees with the forward map only where the loops measured it. Returns
    ``{method: percent}``; raises :class:`ModelError` for an input without
    finite samples.
    """
    u = np.asarray(u_kpa, dtype=float).ravel()
    u = u[np.isfinite(u)]
    if u.size == 0:
        raise ModelError("inverse-after-forward error: no finite input samples")
    lo, hi = s3.u_range_kpa
    target = np.clip(u, lo, hi)
    errors = {}
    for method in PreisachMap.INVERSE_METHODS:
        m = s3.with_inverse_method(method)
        m.reset()
        u_hat = m.inverse_array(m.forward_array(u))
        errors[method] = float(100.0 * np.sqrt(np.mean((u_hat - target) ** 2)) / (hi - lo))
    return errors
