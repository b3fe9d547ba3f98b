"""Device sample counter -> loop clock mapping (DESIGN.md: not packet arrival times)."""
import numpy as np

from studyrunner.emgsync import CounterClockMap


def test_recovers_offset_and_drift_from_jittery_arrivals():
    rng = np.random.default_rng(3)
    rate, true_offset, true_drift = 1037.0, 12.5, 1.0002
    cmap = CounterClockMap(rate)
    index = 0
    for _ in range(3000):                       # 30 s of 100 Hz reads
        index += int(rng.integers(8, 13))
        latency = 0.002 + rng.exponential(0.004)   # arrival is always late
        cmap.observe(index, true_offset + true_drift * index / rate + latency)
    times = cmap.host_times(0, 5)
    expected = true_offset + true_drift * np.arange(5) / rate
    # within the smallest latency seen (2 ms floor) plus a fraction of a sample
    np.testing.assert_allclose(times, expected, atol=0.0035)
    assert abs(cmap.drift - true_drift) < 2e-5


def test_exact_counter_gives_exact_times():
    cmap = CounterClockMap(1000.0)
    for k in range(1, 50):
        cmap.observe(10 * k, 10 * k / 1000.0)
    np.testing.assert_allclose(cmap.host_times(100, 3), [0.1, 0.101, 0.102], atol=1e-12)
