"""``studyrunner analyze DATA_DIR --out RESULTS_DIR``: tables, figures and report of a study (Sections IV-V)."""
from __future__ import annotations

__all__ = ["add_arguments", "run"]

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data_dir", metavar="DATA_DIR", type=Path, help="folder holding <study>/sub-<id>/ses-*/")
    parser.add_argument("--out", required=True, type=Path, metavar="RESULTS_DIR",
                        help="folder for tables/, figures/ and report.md (created if needed)")
    parser.add_argument("--include-simulated", action="store_true",
                        help="also analyse simulated (dry-run) sessions; refused by default")
    parser.add_argument("--include-partial", action="store_true",
                        help="also analyse sessions that stopped early, their complete trials only "
                             "(excluded by default; report.md lists what was left out either way)")
    parser.add_argument("--inference", choices=("satterthwaite", "wald"), default="satterthwaite",
                        help="study 2 mixed-model tests: t with Satterthwaite degrees of freedom as R lmerTest "
                             "(default), or Wald z")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="worker processes for reading, metrics and figures (default: one per core; 1: none)")
    parser.add_argument("--figure-formats", type=_formats, default=("png", "pdf"), metavar="LIST",
                        help="formats each figure is rendered in beside its CSV, comma-separated: png,pdf "
                             "(default), png, pdf, or none (the CSVs only: most of the drawing time saved)")
    parser.add_argument("--force", action="store_true",
                        help="write into a session folder, the data folder, or a folder holding results that "
                             "analyze did not write (never over a recording or a session file)")


def _formats(text: str) -> tuple[str, ...]:
    """``png,pdf`` -> ("png", "pdf"); ``none`` -> (); anything else: argparse's one-line error."""
    names = [name.strip().lower() for name in text.split(",") if name.strip()]
    if names == ["none"]:
        return ()
    unknown = [name for name in names if name not in ("png", "pdf")]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"{text!r}: give png, pdf, png,pdf or none")
    return tuple(names)


def run(args: argparse.Namespace) -> int:
    from analysis.pipeline import (  # the other commands start without it
        RESULT_ENTRIES,
        RESULTS_MARKER,
        analyze,
    )
    from studyrunner.storage.guard import check_output_dir

    from ._console import StepProgress

    check_output_dir(args.out, force=args.force, data_dir=args.data_dir, replaces=RESULT_ENTRIES,
                     owner_marker=RESULTS_MARKER)
    with StepProgress("analyze") as progress:
        result = analyze(args.data_dir, args.out, include_simulated=args.include_simulated,
                         include_partial=args.include_partial, inference=args.inference, progress=progress,
                         jobs=args.jobs, figure_formats=args.figure_formats)
    excluded = len(result.exclusions)
    print(f"analysed {len(result.sessions)} session(s), {len(result.metrics)} trial rows; "
          f"{excluded} item(s) excluded or noted (see report)")
    print(f"report: {result.report}")
    return 0
