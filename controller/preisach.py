"""Preisach hysteresis through the Everett map: static map S3 (Sections III-B-1, III-C, IV-A).

Everett function and prediction (Mayergoyz 1986). With relays that are 0
(down) or 1 (up) and a weight density ``mu``, the Everett function is the
weight of the triangle ``E(a, b) = int_{b <= beta <= alpha <= a} mu``
(``E(a, a) = 0``). The memory is the staircase of alternating dominant
extrema ``M_1 > M_2 > ...`` (maxima) and ``x_lo = m_0 < m_1 < m_2 < ...``
(minima) left after the wiping-out property has erased every pair dominated
by a later extremum. The output is

    y = y_min + sum_k [E(M_k, m_{k-1}) - E(M_k, m_k)],

the current input closing the staircase (``m_n = x`` while falling,
``M_n = x`` while rising, ``E(x, x) = 0``). :class:`EverettMap` keeps the
output at every stored turning point, so one call costs one Everett lookup:
``y = y(m_last) + E(x, m_last)`` while rising, ``y = y(M_last) - E(M_last, x)``
while falling. ``y_min`` is the output at the range's minimum after coming
down from its maximum (negative saturation).

Everett surface from concentric loops (the paper's "Everett contour").
A loop between the input extremes ``m_i < 0 < M_i`` gives, by the argument
above, ``E(M_i, b) = y(M_i) - y_unloading(b)`` along the row ``alpha = M_i``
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
as ``inverse_map`` (``inverse_method="swap"``). By default
(``inverse_method="exact"``) :meth:`PreisachMap.inverse` instead solves the
forward surface on its own copy of the memory (:meth:`EverettMap.solve`),
which is the exact inverse of the identified forward map for every input
history; the swapped surface agrees with it along the calibration loops
only (see :class:`PreisachMap`). Forward and inverse keep their own memory.

Start state (``reset``): the memory the calibration leaves. The forward map
is driven from negative saturation through the loops' extrema, major loop
first (``M_1, m_1, M_2, m_2, ...``), then to 0 kPa: a coarse AC
demagnetisation made of measured reversal points only (every Everett value
it uses lies on a measured contour). The inverse side starts from the same
state: the exact inverse replays the same inputs, the swapped map the
forward map's outputs along them.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .errors import IdentificationError, ModelError
from .loops import N_POINTS, LoopBranches, preprocess_loops
from .static_maps import StaticMap, fit_static_maps

__all__ = [
    "N_GRID",
    "EverettMap",
    "PreisachMap",
    "fit_everett",
    "preisach_from_branches",
    "fit_static_maps",
]

N_GRID = 101
"""Default number of grid nodes per axis of an Everett surface."""

_NAN = float("nan")
_MIN_SLOPE_FRACTION = 2e-3  # reversible part added to the surface: every branch strictly increasing
_EVERETT_KEYS = {"x_lo", "x_hi", "y_min", "everett", "start"}


class EverettMap:
    """One Everett surface ``E(alpha, beta)`` on a uniform grid plus Preisach memory.

    ``everett`` is a square ``(n, n)`` array with ``everett[i, j] = E(x_i, x_j)``
    for ``i >= j`` on the grid ``x = linspace(x_lo, x_hi, n)`` (entries above
    the diagonal are ignored, the diagonal must be 0). ``y_min`` is the output
    at ``x_lo`` in negative saturation; ``start`` the input sequence that
    :meth:`reset` replays from negative saturation (empty: stay saturated).
    Inputs are clamped to ``[x_lo, x_hi]``; a NaN input gives NaN and leaves
    the memory untouched.
    """

    def __init__(
        self, x_lo: float, x_hi: float, everett: Any, y_min: float, start: Sequence[float] = ()
    ) -> None:
        x_lo, x_hi, y_min = float(x_lo), float(x_hi), float(y_min)
        if not (math.isfinite(x_lo) and math.isfinite(x_hi) and x_lo < x_hi):
            raise ModelError(f"Everett map: need finite x_lo < x_hi, got [{x_lo}, {x_hi}]")
        if not math.isfinite(y_min):
            raise ModelError(f"Everett map: y_min must be finite, got {y_min}")
        try:
            grid = np.array(everett, dtype=float)
        except (TypeError, ValueError) as error:
            raise ModelError(f"Everett map: surface is not numeric ({error})") from error
        if grid.ndim != 2 or grid.shape[0] != grid.shape[1] or grid.shape[0] < 3:
            raise ModelError(f"Everett map: surface must be a square array of side >= 3, got shape {grid.shape}")
        lower = np.tril(grid)
        if not np.all(np.isfinite(lower)):
            raise ModelError("Everett map: surface has NaN/inf values below the diagonal")
        if np.any(np.diag(grid) != 0.0):
            raise ModelError("Everett map: surface must be 0 on the diagonal (E(a, a) = 0)")
        try:
            start_list = [float(v) for v in start]
        except (TypeError, ValueError) as error:
            raise ModelError(f"Everett map: start sequence is not numeric ({error})") from error
        if not all(math.isfinite(v) for v in start_list):
            raise ModelError("Everett map: start sequence has NaN/inf values")
        n = grid.shape[0]
        self.x_lo, self.x_hi, self.y_min = x_lo, x_hi, y_min
        self.n_grid = n
        self.start: tuple[float, ...] = tuple(start_list)
        self._lower = lower
        square = lower - lower.T
        self._es: list[list[float]] = square.tolist()
        self._inv_h = (n - 1) / (x_hi - x_lo)
        self._nm = n - 2
        self.y_max = y_min + float(lower[n - 1, 0])
        """Output at ``x_hi`` in positive saturation, ``y_min + E(x_hi, x_lo)``."""
        self.reset()

    @property
    def grid(self) -> np.ndarray:
        """The input grid ``linspace(x_lo, x_hi, n_grid)``."""
        return np.linspace(self.x_lo, self.x_hi, self.n_grid)

    @property
    def everett(self) -> np.ndarray:
        """Copy of the surface (lower triangle, zeros above the diagonal)."""
        return self._lower.copy()

    @property
    def memory(self) -> tuple[float, ...]:
        """Stored turning points, oldest first (alternating max, min, ...), then the current input."""
        return (*self._ext[1:], self._x)

    def value(self, alpha: float, beta: float) -> float:
        """Interpolated ``E(alpha, beta)`` (bilinear on the grid, inputs clamped)."""
        lo, hi = self.x_lo, self.x_hi
        return self._e(min(max(float(alpha), lo), hi), min(max(float(beta), lo), hi))

    def _e(self, a: float, b: float) -> float:
        fa = (a - self.x_lo) * self._inv_h
        i = int(fa)
        if i > self._nm:
            i = self._nm
        fa -= i
        fb = (b - self.x_lo) * self._inv_h
        j = int(fb)
        if j > self._nm:
            j = self._nm
        fb -= j
        r0 = self._es[i]
        r1 = self._es[i + 1]
        v0 = r0[j] + (r0[j + 1] - r0[j]) * fb
        v1 = r1[j] + (r1[j + 1] - r1[j]) * fb
        return v0 + (v1 - v0) * fa

    def reset(self) -> None:
        """Negative saturation, then replay the ``start`` sequence."""
        self._ext: list[float] = [self.x_lo]
        self._yv: list[float] = [self.y_min]
        self._x = self.x_lo
        self._y = self.y_min
        self._desc = False
        for v in self.start:
            self.predict(v)

    def predict(self, x: float) -> float:
        """Output for the next input sample; updates the memory (wiping-out property)."""
        if x != x:
            return _NAN
        if x < self.x_lo:
            x = self.x_lo
        elif x > self.x_hi:
            x = self.x_hi
        xp = self._x
        if x == xp:
            return self._y
        ext = self._ext
        yv = self._yv
        if x > xp:
            if self._desc:  # the previous input was a minimum
                ext.append(xp)
                yv.append(self._y)
                self._desc = False
            while len(ext) > 2 and x >= ext[-2]:  # wipe out dominated (max, min) pairs
                del ext[-2:]
                del yv[-2:]
            y = yv[-1] + self._e(x, ext[-1])
        else:
            if not self._desc:  # the previous input was a maximum
                ext.append(xp)
                yv.append(self._y)
                self._desc = True
            while len(ext) > 2 and x <= ext[-2]:
                del ext[-2:]
                del yv[-2:]
            y = yv[-1] - self._e(ext[-1], x)
        self._x = x
        self._y = y
        return y

    def predict_array(self, x: Any) -> np.ndarray:
        """:meth:`predict` over a sequence, continuing the memory."""
        step = self.predict
        return np.array([step(float(v)) for v in np.asarray(x, dtype=float).ravel()], dtype=float)

    def solve(self, y: float) -> float:
        """Exact inverse on this map's own memory: the input whose :meth:`predict` gives ``y``.

        The staircase is updated exactly as :meth:`predict` would for that
        input (a rising output wipes out every stored maximum whose output it
        reaches, a falling one every stored minimum), then the new branch
        ``y = y(m) + E(x, m)`` (rising) or ``y = y(M) - E(M, x)`` (falling) is
        solved for ``x``: with the turning point fixed, the bilinear surface is
        piecewise linear in ``x`` between grid nodes, so a binary search over
        the nodes and one linear solve give ``x`` to rounding error. ``y`` is
        clamped to ``[y_min, y_max]``; NaN gives NaN and leaves the memory alone.
        """
        if y != y:
            return _NAN
        if y < self.y_min:
            y = self.y_min
        elif y > self.y_max:
            y = self.y_max
        yp = self._y
        if y == yp:
            return self._x
        ext = self._ext
        yv = self._yv
        if y > yp:
            if self._desc:
                ext.append(self._x)
                yv.append(yp)
                self._desc = False
            wiped = None
            while len(ext) > 2 and y >= yv[-2]:
                wiped = ext[-2]
                del ext[-2:]
                del yv[-2:]
            m = ext[-1]
            x = self._solve_column(m, y - yv[-1], m, ext[-2] if len(ext) > 2 else self.x_hi)
            if wiped is not None and x < wiped:  # rounding: predict(x) must wipe the same pairs
                x = wiped
            while len(ext) > 2 and x >= ext[-2]:  # and the same rule on x as predict()
                del ext[-2:]
                del yv[-2:]
            m = ext[-1]
            self._y = yv[-1] + self._e(x, m)
        else:
            if not self._desc:
                ext.append(self._x)
                yv.append(yp)
                self._desc = True
            wiped = None
            while len(ext) > 2 and y <= yv[-2]:
                wiped = ext[-2]
                del ext[-2:]
                del yv[-2:]
            big = ext[-1]
            x = self._solve_row(big, yv[-1] - y, ext[-2] if len(ext) > 2 else self.x_lo, big)
            if wiped is not None and x > wiped:
                x = wiped
            while len(ext) > 2 and x <= ext[-2]:
                del ext[-2:]
                del yv[-2:]
            big = ext[-1]
            self._y = yv[-1] - self._e(big, x)
        self._x = x
        return x

    def _solve_column(self, b: float, target: float, x0: float, x1: float) -> float:
        """``x`` in ``[x0, x1]`` with ``E(x, b) = target`` (non-decreasing in ``x``)."""
        lo, inv_h, es = self.x_lo, self._inv_h, self._es
        fb = (b - lo) * inv_h
        j = int(fb)
        if j > self._nm:
            j = self._nm
        fb -= j
        i_lo = int((x0 - lo) * inv_h) + 1
        i_hi = math.ceil((x1 - lo) * inv_h) - 1
        a, c = i_lo, i_hi + 1
        while a < c:
            mid = (a + c) // 2
            r = es[mid]
            if r[j] + (r[j + 1] - r[j]) * fb >= target:
                c = mid
            else:
                a = mid + 1
        h = 1.0 / inv_h
        if a > i_lo:
            r = es[a - 1]
            xl, vl = lo + (a - 1) * h, r[j] + (r[j + 1] - r[j]) * fb
        else:
            xl, vl = x0, self._e(x0, b)
        if a <= i_hi:
            r = es[a]
            xr, vr = lo + a * h, r[j] + (r[j + 1] - r[j]) * fb
        else:
            xr, vr = x1, self._e(x1, b)
        return _linear_root(xl, vl, xr, vr, target)

    def _solve_row(self, a_top: float, target: float, x0: float, x1: float) -> float:
        """``x`` in ``[x0, x1]`` with ``E(a_top, x) = target`` (non-increasing in ``x``)."""
        lo, inv_h = self.x_lo, self._inv_h
        fa = (a_top - lo) * inv_h
        i = int(fa)
        if i > self._nm:
            i = self._nm
        fa -= i
        r0 = self._es[i]
        r1 = self._es[i + 1]
        j_lo = int((x0 - lo) * inv_h) + 1
        j_hi = math.ceil((x1 - lo) * inv_h) - 1
        a, c = j_lo, j_hi + 1
        while a < c:  # first node whose value is below the target
            mid = (a + c) // 2
            if r0[mid] + (r1[mid] - r0[mid]) * fa < target:
                c = mid
            else:
                a = mid + 1
        h = 1.0 / inv_h
        if a > j_lo:
            xl, vl = lo + (a - 1) * h, r0[a - 1] + (r1[a - 1] - r0[a - 1]) * fa
        else:
            xl, vl = x0, self._e(a_top, x0)
        if a <= j_hi:
            xr, vr = lo + a * h, r0[a] + (r1[a] - r0[a]) * fa
        else:
            xr, vr = x1, self._e(a_top, x1)
        return _linear_root(xl, vl, xr, vr, target)

    def copy(self) -> EverettMap:
        """Same surface and start sequence, fresh memory."""
        return EverettMap(self.x_lo, self.x_hi, self._lower, self.y_min, self.start)

    def to_dict(self) -> dict[str, Any]:
        """Parameters as plain lists/floats; the surface as its lower-triangle rows."""
        rows = self._lower.tolist()
        return {
            "x_lo": self.x_lo,
            "x_hi": self.x_hi,
            "y_min": self.y_min,
            "everett": [row[: i + 1] for i, row in enumerate(rows)],
            "start": list(self.start),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EverettMap:
        """Inverse of :meth:`to_dict` (exact)."""
        if not isinstance(d, Mapping) or set(d) != _EVERETT_KEYS:
            keys = sorted(d) if isinstance(d, Mapping) else type(d).__name__
            raise ModelError(f"Everett map: expected keys {sorted(_EVERETT_KEYS)}, got {keys}")
        rows = d["everett"]
        if not isinstance(rows, Sequence) or len(rows) < 3:
            raise ModelError("Everett map: 'everett' must be a list of at least 3 rows")
        n = len(rows)
        square = np.zeros((n, n))
        for i, row in enumerate(rows):
            if not isinstance(row, Sequence) or len(row) != i + 1:
                raise ModelError(f"Everett map: row {i} of 'everett' must have {i + 1} values")
            try:
                square[i, : i + 1] = np.asarray(row, dtype=float)
            except (TypeError, ValueError) as error:
                raise ModelError(f"Everett map: row {i} of 'everett' is not numeric ({error})") from error
        return cls(d["x_lo"], d["x_hi"], square, d["y_min"], d["start"])


def _linear_root(xl: float, vl: float, xr: float, vr: float, target: float) -> float:
    """Root of the line through ``(xl, vl)``, ``(xr, vr)`` at ``target``, kept in ``[min, max]`` of the x's."""
    if vr == vl:
        return xl
    x = xl + (target - vl) * (xr - xl) / (vr - vl)
    a, b = (xl, xr) if xl <= xr else (xr, xl)
    return a if x < a else b if x > b else x


class PreisachMap(StaticMap):
    """S3 (Section IV-A): the forward Everett map ``u -> theta`` and the swapped one ``theta -> u``.

    ``forward`` is identified from the loops, ``inverse`` from the same loops
    with input and output swapped (Section III-C). ``inverse_method`` says how
    :meth:`inverse` works, each way with its own memory:

    - ``"exact"`` (default): :meth:`EverettMap.solve` on a private copy of the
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
    INVERSE_METHODS: ClassVar[tuple[str, ...]] = ("exact", "swap")

    def __init__(self, forward: EverettMap, inverse: EverettMap, inverse_method: str = "exact") -> None:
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


def preisach_from_branches(branches: Sequence[LoopBranches], n_grid: int = N_GRID) -> PreisachMap:
    """S3 from pre-processed concentric loops (major first), see the module docstring.

    Forward contours use ``theta(u)`` of each loop; the inverse contours the
    same branches read as ``u(theta)`` on a uniform output grid (swapping
    input and output, Section III-C).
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
    return PreisachMap(forward, inverse)


def fit_everett(
    loops: Sequence[tuple[Any, Any]], n_grid: int = N_GRID, n_points: int = N_POINTS
) -> PreisachMap:
    """S3 from raw concentric loops ``[(u_kpa, theta_deg), ...]`` (loop1 = major .. loopN).

    Pre-processing as :func:`controller.loops.preprocess_loops`, then
    :func:`preisach_from_branches`. Raises :class:`IdentificationError`
    naming the offending loop.
    """
    return preisach_from_branches(preprocess_loops(loops, n_points), n_grid)
