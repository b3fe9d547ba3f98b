"""Benchmark: cost of one 100 Hz loop tick on the simulated rig, for both pouch actuators.

Run: ``python benchmarks/bench_simulator.py [--seconds 60] [--rate 100] [--gc]``

Each tick does what the study runner's loop does to the backend: ``read()``
(integrating 10 internal 1 ms steps of wrist, rig, pneumatics, muscles and
the person's neural controller), ``cue()`` of a 0.5 Hz triangle target,
``command()`` of a 1 Hz sine pressure, and ``read_available()`` of the EMG at
1037 Hz on four channels, on virtual time with the study-2 springs. Every tick
is timed with ``time.perf_counter_ns``; the table gives the median and p99
per tick in microseconds and the real-time ratio (simulated seconds per
wall second, from the mean). Garbage collection is paused as the runner
pauses it during a trial, unless ``--gc`` is given. Target: >= 200x real
time. No assertions.
"""
from __future__ import annotations

import argparse
import gc
import math
import time

import numpy as np

from data_schema.rig import ParticipantTask
from hardware.sim import SimulatedRig


def triangle_deg(t_s: float, frequency_hz: float = 0.5, amplitude_deg: float = 20.0) -> float:
    phase = (t_s * frequency_hz) % 1.0
    return amplitude_deg * (4 * phase if phase < 0.25 else (2 - 4 * phase if phase < 0.75 else 4 * phase - 4))


def bench(actuator: str, seconds: float, rate_hz: float) -> np.ndarray:
    now = [0.0]
    rig = SimulatedRig(participant_id="BENCH01", actuator=actuator, springs=True, time_source=lambda: now[0])
    ticks = int(round(seconds * rate_hz))
    cost_ns = np.empty(ticks, dtype=np.int64)
    clock = time.perf_counter_ns
    with rig:
        emg = rig.emg().start()
        for k in range(ticks):
            t = k / rate_hz
            start = clock()
            now[0] = t
            rig.read()
            rig.cue(triangle_deg(t), ParticipantTask.TRACK)
            rig.command(40.0 * math.sin(2.0 * math.pi * t))
            emg.read_available()
            cost_ns[k] = clock() - start
        emg.stop()
    return cost_ns / 1000.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per actuator (>= 60)")
    parser.add_argument("--rate", type=float, default=100.0, help="loop rate in Hz")
    parser.add_argument("--gc", action="store_true", help="leave garbage collection on")
    args = parser.parse_args()
    print(f"simulated rig, {args.seconds:g} s per actuator at {args.rate:g} Hz, EMG 4 x 1037 Hz, "
          f"gc {'on' if args.gc else 'paused'}")
    print(f"{'actuator':<12} {'median_us':>10} {'p99_us':>10} {'mean_us':>10} {'realtime_x':>11}")
    for actuator in ("small_pouch", "large_pouch"):
        if not args.gc:
            gc.collect()
            gc.disable()
        try:
            us = bench(actuator, args.seconds, args.rate)
        finally:
            gc.enable()
        ratio = (1e6 / args.rate) / float(np.mean(us))
        print(f"{actuator:<12} {np.median(us):10.1f} {np.percentile(us, 99):10.1f} {np.mean(us):10.1f} {ratio:11.0f}")


if __name__ == "__main__":
    main()
