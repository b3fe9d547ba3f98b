"""``studyrunner frequency-response``: the design study of Section II-C (Eq. 10-12, Fig. 2b).

The numbers and the figure come from ``controller.design_study``; the files are written by
``analysis.figures.design_study``, the same writer the analysis uses for Fig. 2b.
"""
from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_arguments", "run"]



def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder (created if needed)")
    parser.add_argument("--alpha", type=float, default=0.3, help="assistance factor alpha in (0, 1] (default 0.3)")
    parser.add_argument("--k", type=float, default=1.5, help="joint stiffness k, N m/rad (default 1.5)")
    parser.add_argument("--b", type=float, default=0.03, help="joint damping b, N m s/rad (default 0.03)")
    parser.add_argument("--kp", type=float, default=50.0, help="human feedback gain Kp (default 50)")
    parser.add_argument(
        "--muscle-rise-s", type=float, default=0.06, help="10-90 %% rise time of the muscle lag L, s (default 0.06)"
    )
    parser.add_argument(
        "--actuator-cutoff-hz", type=float, default=0.5, help="cut-off of the actuator lag S, Hz (default 0.5)"
    )
    parser.add_argument("--force", action="store_true",
                        help="replace the figure's files from an earlier run (or write into a session folder)")


def run(args: argparse.Namespace) -> int:
    from analysis.figures import design_study
    from controller.design_study import FILE_STEM
    from studyrunner.errors import StudyRunnerError
    from studyrunner.storage.guard import check_output_dir

    from ._console import StepProgress

    names = [f"{FILE_STEM}.{ext}" for ext in ("csv", "png", "pdf")]
    check_output_dir(args.out, force=args.force, replaces=names)  # without --force: none of them exists
    try:
        with StepProgress("frequency-response") as progress:
            progress("computing the effort response of no, static and dynamic control (Eq. 10-12)")
            paths = design_study(args.out, alpha=args.alpha, k=args.k, b=args.b, kp=args.kp,
                                 muscle_rise_s=args.muscle_rise_s, actuator_cutoff_hz=args.actuator_cutoff_hz)
    except OSError as error:
        if not args.force:  # none of them was there: a figure written by half is taken away
            for name in names:
                (args.out / name).unlink(missing_ok=True)
        raise StudyRunnerError(f"cannot write the design study into {args.out}: {error}") from error
    for path in paths:
        print(path)
    return 0
