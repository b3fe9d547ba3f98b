"""Benchmark: per-step cost of every control law and the time to identify all six models.

Run: ``python benchmarks/bench_controller.py [--steps 100000] [--seed 0]``

A known Hammerstein system is generated here (a discrete Preisach model of
relay hysterons plus a reversible linear part, followed by a second-order
P(z) with a 2 Hz bandwidth and one zero), driven by the shared calibration
excitation (140 s at 100 Hz) with 30 dB measurement noise. The script times
:func:`controller.identify.identify` on that recording, then steps each law
made by :func:`controller.laws.make_law` with ``time.perf_counter_ns`` around
every ``step()`` call on a random wrist trajectory, and prints a table of
median and p99 per-step times in microseconds. Targets: ``dynamic`` p99 <= 50
us, identification <= 3 s. No assertions.
"""
from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np
from scipy import signal

from controller.excitation import calibration_excitation
from controller.identify import identify
from controller.laws import LAW_NAMES, make_law

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "controller"))
from hammerstein_testsystem import DT as DT_S  # noqa: E402  (the known system the tests identify too)
from hammerstein_testsystem import MAX_EXT_KPA, MAX_FLEX_KPA, preisach_system, true_plant  # noqa: E402


def calibration_recording(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
    """140 s, 100 Hz calibration of the known system with 30 dB noise on the angle."""
    exc = calibration_excitation(MAX_FLEX_KPA, MAX_EXT_KPA, DT_S)
    b, a = true_plant()
    clean = signal.lfilter(b, a, preisach_system(exc.u_kpa))
    rng = np.random.default_rng(seed)
    noisy = clean + rng.normal(scale=np.std(clean) * 10 ** (-30 / 20), size=clean.size)
    return exc.t_s, exc.u_kpa, noisy, exc.segments


def time_identification(seed: int, repeats: int = 3) -> tuple[float, object]:
    t, u, theta, segments = calibration_recording(seed)
    best = float("inf")
    result = None
    for _ in range(repeats):
        start = time.perf_counter()
        result = identify(t, u, theta, segments)
        best = min(best, time.perf_counter() - start)
    return best, result


def time_law(law, theta: np.ndarray, target: np.ndarray) -> np.ndarray:
    times = np.empty(theta.size, dtype=np.int64)
    step = law.step
    clock = time.perf_counter_ns
    th, tg = theta.tolist(), target.tolist()
    gc.disable()
    try:
        for i in range(theta.size):
            t = i * DT_S
            t0 = clock()
            step(th[i], tg[i], t)
            times[i] = clock() - t0
    finally:
        gc.enable()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    ident_s, result = time_identification(args.seed)
    models = result.models

    rng = np.random.default_rng(args.seed + 1)
    n = max(args.steps, 100_000)
    t = np.arange(n) * DT_S
    target = 20.0 * np.sin(2.0 * np.pi * 0.5 * t)
    theta = target + np.cumsum(rng.normal(scale=0.05, size=n)) * 0.1 + rng.normal(scale=0.2, size=n)

    rows = []
    for name in LAW_NAMES:
        law = make_law(
            name, models, alpha=0.3, lpv_gamma=0.83, lpv_lower_deg=5.0, lpv_upper_deg=10.0,
            u_range_kpa=result.u_range_kpa,
        )
        times_us = time_law(law, theta, target) / 1000.0
        rows.append((name, float(np.median(times_us)), float(np.percentile(times_us, 99)), float(times_us.max())))

    print(f"control-law step time over {n} steps (microseconds, time.perf_counter_ns per call)")
    print(f"{'law':<14}{'median':>10}{'p99':>10}{'max':>10}")
    for name, med, p99, mx in rows:
        print(f"{name:<14}{med:>10.2f}{p99:>10.2f}{mx:>10.1f}")
    dyn_p99 = next(p99 for name, _, p99, _ in rows if name == "dynamic")
    print(f"target: dynamic p99 <= 50 us -> measured {dyn_p99:.2f} us")
    print(f"identification of S1-D3 from 140 s at 100 Hz: {ident_s:.2f} s (best of 3; target <= 3 s)")
    print(result.fit_table().drop(columns=["p_poles"]).to_string(index=False))


if __name__ == "__main__":
    main()
