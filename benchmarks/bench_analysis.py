"""Benchmark: wall time and peak memory of ``analysis.pipeline.analyze`` on a whole study.

Run: ``python benchmarks/bench_analysis.py [DATA_DIR] [--out RESULTS_DIR] [--include-simulated]``

Without DATA_DIR a synthetic study 2 data set is written to a temporary
folder with the test fixtures (tests/analysis/fixtures.py) at the durations of
protocols/study2_assistance.yaml: 8 participants, calibration 140 s, MVC 3 x 2
x 5 s, tracking at 8/40/80/120 deg/s for 30/20/20/20 s under none, static,
dynamic (3 trials each) plus dynamic without LPV at 8 deg/s, target reaching
with 15 targets under none, static, dynamic (3 trials each); EMG at 1037 Hz.

Prints the stage timings (from the progress callback), the total wall time,
the peak Python heap (tracemalloc, run separately because tracing slows the
run) and the process's peak resident set (ru_maxrss). No assertions.
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build_dataset(root: Path) -> Path:
    """The synthetic 8-participant study 2 data set at full trial durations."""
    sys.path.insert(0, str(ROOT / "tests" / "analysis"))
    from fixtures import build_study2

    build_study2(root, participants=[f"{i:02d}" for i in range(1, 9)], speeds_dps=(8.0, 40.0, 80.0, 120.0),
                 trials_per_condition=3, tracking_s={8.0: 30.0, 40.0: 20.0, 80.0: 20.0, 120.0: 20.0},
                 reaching_hold_s=2.5, reaching_targets=(-20.0, -10.0, 0.0, 10.0, 20.0) * 3,
                 calibration_s=140.0, mvc_s=5.0, mvc_repetitions=3)
    return root


def _size_mb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data_dir", nargs="?", type=Path, help="session data to analyse (default: synthetic)")
    parser.add_argument("--out", type=Path, help="results folder (default: a temporary folder)")
    parser.add_argument("--include-simulated", action="store_true")
    parser.add_argument("--no-tracemalloc", action="store_true", help="skip the second, traced run")
    args = parser.parse_args(argv)

    from analysis.pipeline import analyze

    with tempfile.TemporaryDirectory(prefix="bench_analysis_") as tmp:
        tmp_path = Path(tmp)
        data_dir = args.data_dir
        if data_dir is None:
            started = time.perf_counter()
            data_dir = build_dataset(tmp_path / "data")
            print(f"synthetic data set: {time.perf_counter() - started:.1f} s to write, {_size_mb(data_dir):.0f} MB")
        out = args.out or tmp_path / "results"

        stages: dict[str, float] = {}
        last = {"stage": None, "t": time.perf_counter()}

        def progress(message: str) -> None:
            stage = message.split(" ", 1)[0]
            now = time.perf_counter()
            if last["stage"] is not None:
                stages[last["stage"]] = stages.get(last["stage"], 0.0) + now - last["t"]
            last.update(stage=stage, t=now)

        started = time.perf_counter()
        result = analyze(data_dir, out, include_simulated=args.include_simulated, progress=progress)
        wall = time.perf_counter() - started
        stages[last["stage"]] = stages.get(last["stage"], 0.0) + time.perf_counter() - last["t"]
        print(f"analyze: {len(result.sessions)} sessions, {len(result.metrics)} metric rows, "
              f"{len(result.figures)} figure files, {len(result.exclusions)} exclusions/notes")
        for stage, seconds in sorted(stages.items(), key=lambda item: -item[1]):
            print(f"  {stage:<12s} {seconds:7.2f} s")
        print(f"wall time: {wall:.2f} s")
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print(f"peak RSS of this process (ru_maxrss, includes the data set build): {rss / 1024:.0f} MB")
        if not args.no_tracemalloc:
            tracemalloc.start()
            analyze(data_dir, tmp_path / "traced", include_simulated=args.include_simulated)
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            print(f"peak Python heap during analyze (tracemalloc): {peak / 1e6:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
