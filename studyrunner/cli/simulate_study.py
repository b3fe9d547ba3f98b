"""``studyrunner simulate-study PROTOCOL... --participants N --out DIR``: size a study on simulated participants.

Dry-runs the protocol (or several, each participant running them in the order given: study 1's
small-pouch and large-pouch sessions) for N simulated participants in parallel worker processes (each session
written under DIR/data as ``run --dry-run`` writes it), analyses them into DIR/results
(``analyze --include-simulated``), then re-estimates every published number on bootstrap
resamples of the participants (``analysis.power``): its simulated estimate, a 95 % interval
and the fraction of resamples in which it reaches significance, a simulated power.
"""
from __future__ import annotations

__all__ = ["add_arguments", "run"]

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("protocols", metavar="PROTOCOL", type=Path, nargs="+",
                        help="protocol YAML to dry-run; several: each participant runs them in this order")
    parser.add_argument("--participants", type=int, default=8, metavar="N",
                        help="number of simulated participants (default: 8)")
    parser.add_argument("--jobs", type=int, default=None, metavar="J",
                        help="worker processes for the dry runs and the analysis (default: one per core)")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="a new folder: the sessions go to DIR/data, tables and figures to DIR/results")
    parser.add_argument("--resamples", type=int, default=100, metavar="B",
                        help="bootstrap resamples of the participants for the intervals and power (default: 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap resampling (default: 0)")


def _check_out(out: Path) -> None:
    """A new study's folder: no sessions in DIR/data yet, and DIR/results analyze's or empty."""
    from analysis.pipeline import RESULT_ENTRIES, RESULTS_MARKER
    from studyrunner.errors import StudyRunnerError
    from studyrunner.storage.guard import check_output_dir

    if out.exists() and not out.is_dir():
        raise StudyRunnerError(f"{out}: is a file, not a folder")
    data = out / "data"
    if data.is_dir() and any(data.iterdir()):
        raise StudyRunnerError(f"{data} already holds sessions: a new study needs a new --out folder "
                               "(a second run would pool two studies of the same participants)")
    check_output_dir(out / "results", replaces=RESULT_ENTRIES, owner_marker=RESULTS_MARKER)


def _lines(power) -> list[str]:
    """The power table as text: one published number a line."""
    from studyrunner.texttable import text_table

    def number(value: float, digits: int = 1) -> str:
        return "-" if value != value else f"{value:.{digits}f}"

    rows = []
    for row in power.itertuples(index=False):
        versus = f" vs {row.reference}" if isinstance(row.reference, str) and row.reference else ""
        interval = "-" if row.ci_low != row.ci_low else f"[{number(row.ci_low)}, {number(row.ci_high)}]"
        rows.append([row.metric, row.trajectory, f"{row.condition}{versus}", row.quantity, str(row.published),
                     number(row.this_study), interval, number(row.significant_fraction, 2)])
    header = ["metric", "trajectory", "condition", "quantity", "paper", "simulated", "95 % CI", "significant"]
    return text_table(header, rows, right={5, 7})


def run(args: argparse.Namespace) -> int:
    from analysis.pipeline import analyze  # imported here: the other commands start without it
    from analysis.power import bootstrap_replication, check_bootstrap
    from analysis.published import SHIPPED_STUDIES
    from analysis.tables import write_csv
    from studyrunner.errors import StudyRunnerError
    from studyrunner.simstudy import simulate_sessions, simulated_participants

    from ._console import StepProgress

    if args.participants < 2:
        raise StudyRunnerError(f"--participants must be at least 2 to size a study, got {args.participants}")
    check_bootstrap(args.resamples, args.seed)  # before the dry runs, not after them
    participants = simulated_participants(args.participants)
    _check_out(args.out)
    data_dir, results_dir = args.out / "data", args.out / "results"
    with StepProgress("simulate-study") as progress:
        runs = simulate_sessions(args.protocols, participants, data_dir, jobs=args.jobs, progress=progress)
    stopped = [r for r in runs if r.status != "complete"]
    for r in stopped:
        print(f"{r.participant_id}: {r.status}: {r.reason}")
    if len(runs) - len(stopped) < 2:
        raise StudyRunnerError(f"only {len(runs) - len(stopped)} of {len(runs)} simulated sessions completed; "
                               "nothing to size a study on")
    with StepProgress("simulate-study analysis") as progress:
        result = analyze(data_dir, results_dir, include_simulated=True, progress=progress, jobs=args.jobs)
    print(f"{len(runs) - len(stopped)} of {len(runs)} simulated sessions complete "
          f"({len(participants)} participants); data: {data_dir}")
    study_ids = set(result.metrics["study"])
    if not study_ids & set(SHIPPED_STUDIES):
        print(f"no published numbers for study {', '.join(sorted(study_ids))} (the paper's are for "
              f"{', '.join(SHIPPED_STUDIES)}): no power table")
        print(f"report: {result.report}")
        return 0
    with StepProgress("simulate-study bootstrap") as progress:
        power = bootstrap_replication(result.metrics, resamples=args.resamples, seed=args.seed,
                                      progress=progress, jobs=args.jobs)
    table = write_csv(power, results_dir / "tables" / "simulated_power.csv")
    print("\n".join(_lines(power)))
    unfitted = power.loc[power["significant_fraction"].notna() & (power["resamples"] < args.resamples)]
    for row in unfitted.itertuples(index=False):
        print(f"{row.metric} {row.trajectory} {row.condition}: {args.resamples - row.resamples} of {args.resamples} "
              "resamples could not be fitted (counted as not significant)")
    print(f"significant: the fraction of {args.resamples} bootstrap resamples of the participants in which "
          "the number reaches p < 0.05 on the paper's side of zero, the simulated power (for a number the "
          "paper reports as n.s., on either side: the chance of contradicting it)")
    print(f"table: {table}")
    print(f"report: {result.report}")
    return 0
