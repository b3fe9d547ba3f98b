"""``studyrunner plan FILE --participant ID``: print a participant's ordered trial plan."""
from __future__ import annotations

__all__ = ["add_arguments", "run"]

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="protocol YAML file")
    parser.add_argument("--participant", required=True, metavar="ID", help="participant id, e.g. P01")
    parser.add_argument("--enrolment", type=int, default=None, metavar="N",
                        help="enrolment number for Latin-square orders (default: the id's trailing digits)")
    parser.add_argument("--json", action="store_true", help="print a JSON document instead of a table")


def run(args: argparse.Namespace) -> int:
    from data_schema.protocol_io import load_protocol
    from studyrunner.planner import format_plan_table, plan_session

    loaded = load_protocol(args.file)
    plan = plan_session(loaded.protocol, args.participant, enrolment=args.enrolment,
                        protocol_sha256=loaded.sha256)
    print(plan.to_json() if args.json else format_plan_table(plan, countdown_s=loaded.protocol.display.countdown_s))
    return 0
