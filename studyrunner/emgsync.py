"""Map an EMG device's sample counter onto the loop clock (DESIGN.md "Hardware package").

Sample ``i`` was taken at device time ``i / rate``. Each read gives the
newest index and the host time it arrived; arrival is always late by a
non-negative, jittery latency, so ``host = offset + drift * device + latency``.
The drift is the least-squares slope over the observations (once they span
``min_span_s``; 1 before), the offset the lower envelope (minimum residual):
the packet that arrived fastest is the best evidence of when samples are
taken. The fit is refreshed every ``refresh_every`` observations so a read
costs O(1) on the loop's thread.
"""
from __future__ import annotations

__all__ = ["CounterClockMap"]

import numpy as np

MAX_FIT_POINTS = 500


class CounterClockMap:
    def __init__(self, rate_hz: float, *, min_span_s: float = 2.0, refresh_every: int = 100,
                 max_observations: int = 20000):
        self.rate_hz = float(rate_hz)
        self.min_span_s = min_span_s
        self.refresh_every = refresh_every
        self._x = np.empty(max_observations)
        self._y = np.empty(max_observations)
        self._n = 0
        self.drift = 1.0
        self.offset: float | None = None
        self._ramp = np.arange(256, dtype=float)

    def observe(self, last_index: int, host_time_s: float) -> None:
        """Sample ``last_index`` had been taken (and arrived) by ``host_time_s``."""
        x = last_index / self.rate_hz
        if self._n < len(self._x):
            self._x[self._n] = x
            self._y[self._n] = host_time_s
            self._n += 1
            if self._n % self.refresh_every == 0:
                self._refit()
        resid = host_time_s - self.drift * x
        if self.offset is None or resid < self.offset:
            self.offset = resid

    def _refit(self) -> None:
        # at most ~MAX_FIT_POINTS evenly spread observations: bounded cost on the loop's thread;
        # the running minimum in observe() still catches every fast arrival in between
        stride = max(1, self._n // MAX_FIT_POINTS)
        x, y = self._x[: self._n : stride], self._y[: self._n : stride]
        if x[-1] - x[0] >= self.min_span_s:
            xc = x - x.mean()
            self.drift = float(np.dot(xc, y - y.mean()) / np.dot(xc, xc))  # least-squares slope
        self.offset = min(float(np.min(y - self.drift * x)),
                          float(self._y[self._n - 1] - self.drift * self._x[self._n - 1]))

    def host_times(self, first_index: int, n: int) -> np.ndarray:
        """Host times of samples ``first_index .. first_index + n - 1``."""
        if n > self._ramp.size:
            self._ramp = np.arange(2 * n, dtype=float)
        step = self.drift / self.rate_hz
        return ((self.offset or 0.0) + step * first_index) + step * self._ramp[:n]
