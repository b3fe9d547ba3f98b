"""Benchmark: identification time and accuracy on random plants it was not tuned on.

Run: ``python benchmarks/bench_identification.py [--plants 24] [--first-seed 0]``

The plants come from ``tests/controller/foreign_plants.py`` (play-operator or
Bouc-Wen hysteresis, then a second-order P(z) with complex poles of 0.5-3 Hz and a
zero in (-0.9, 0.9), unit DC gain; the runner's calibration excitation with sensor
noise, drift and 14-bit encoder quantisation). For each plant the script times
:func:`controller.identify.identify` (``time.perf_counter``, one call) and measures
the worst gain error (percent) and phase error (degrees) of each identified P(z)
of D1-D3 against the true P from 0.1 to 5 Hz, and whether D3's zero lies on the
truth's side of the origin (plants whose zero is at least 0.25 from it). Prints
median and p99 time, then per model the median and worst of each error and how
many plants are within 5 % and 5 degrees. No assertions.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from controller.identify import identify

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "controller"))
from foreign_plants import frequency_errors, plant_set  # noqa: E402  (the plants the tests identify too)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=24)
    parser.add_argument("--first-seed", type=int, default=0)
    args = parser.parse_args(argv)

    times, errors, zero_side = [], {name: [] for name in ("D1", "D2", "D3")}, []
    for plant in plant_set(args.plants, args.first_seed):
        rec = plant.recording()
        start = time.perf_counter()
        result = identify(rec.t_s, rec.u_kpa, rec.theta_deg, rec.segments)
        times.append(time.perf_counter() - start)
        for name, rows in errors.items():
            p = result.models[name].plant
            rows.append(frequency_errors(p.num, p.den, plant))
        d3 = result.models["D3"].plant
        if abs(plant.zero) >= 0.25:
            zero_side.append(np.sign(-d3.num[1] / d3.num[0]) == np.sign(plant.zero))

    t = np.array(times)
    print(f"identification of {t.size} random plants (play / Bouc-Wen + P(z), 0.5-3 Hz poles)")
    print(f"  time: median {np.median(t):.2f} s, p99 {np.percentile(t, 99):.2f} s, max {t.max():.2f} s")
    print("  P(z) error 0.1-5 Hz   gain % median / worst   phase deg median / worst   within 5 % and 5 deg")
    for name, rows in errors.items():
        gain = 100.0 * np.array([g for g, _ in rows])
        phase = np.array([p for _, p in rows])
        within = int(np.sum((gain <= 5.0) & (phase <= 5.0)))
        print(f"  {name}                   {np.median(gain):6.1f} / {gain.max():6.1f}"
              f"            {np.median(phase):6.1f} / {phase.max():6.1f}          {within} of {t.size}")
    print(f"  D3 zero on the truth's side: {sum(zero_side)} of {len(zero_side)} plants with |zero| >= 0.25")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
