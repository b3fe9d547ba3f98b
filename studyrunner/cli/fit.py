"""``studyrunner fit TRIAL_DIR --out model.json [--plots DIR] [--s3-inverse swap|exact]``: identify S1-D3
from a calibration trial."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

S3_INVERSE_CHOICES = ("swap", "exact")
"""``data_schema.protocol.S3_INVERSE_METHODS``, written out here because
importing the protocol models would load pydantic while the parser is built (test_cli_startup)."""
DEFAULT_S3_INVERSE = "exact"
"""``data_schema.protocol.DEFAULT_S3_INVERSE``: what ``fit`` runs without ``--s3-inverse`` (identify's default)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trial_dir", metavar="TRIAL_DIR", type=Path, help="calibration trial folder (kin.tsv, trial.json)")
    parser.add_argument("--out", required=True, type=Path, help="model file to write (JSON)")
    parser.add_argument("--plots", type=Path, default=None, metavar="DIR", help="also write fit plots (PNG) here")
    parser.add_argument("--s3-inverse", choices=S3_INVERSE_CHOICES, default=DEFAULT_S3_INVERSE,
                        help="how S3 and D3 invert their Preisach map: swap (the paper's swapped Everett surface, "
                             f"Section III-C) or exact (numerical inverse of the forward map); default {DEFAULT_S3_INVERSE}")
    parser.add_argument("--force", action="store_true",
                        help="write into a session folder or over an existing file (never over a recording "
                             "or a session file)")


def _poles(poles: tuple[complex, ...]) -> str:
    if not poles:
        return "-"
    return ", ".join(f"{p.real:.4f}{p.imag:+.4f}j" if p.imag else f"{p.real:.4f}" for p in poles)


def format_fit_table(table) -> str:
    """The fit table as aligned text, poles written out, NaN as '-'."""
    shown = table.copy()
    shown["p_poles"] = shown["p_poles"].map(_poles)
    for column in ("nrmse", "loops_nrmse", "p_dc_gain", "f_dc_gain"):
        shown[column] = shown[column].map(lambda v: "-" if math.isnan(v) else f"{v:.4f}")
    for column in ("vaf_percent", "everett_error_percent", "s3_inverse_error_swap_percent",
                   "s3_inverse_error_exact_percent"):
        shown[column] = shown[column].map(lambda v: "-" if math.isnan(v) else f"{v:.2f}")
    shown["s3_inverse"] = shown["s3_inverse"].map(lambda v: v or "-")
    sampling = shown.pop("sampling").iloc[0] if "sampling" in shown and len(shown) else "even"
    return shown.to_string(index=False) + f"\nsampling: {sampling}"


def run(args: argparse.Namespace) -> int:
    from studyrunner.storage.calibration_io import fit_calibration_trial

    from ._console import StepProgress

    with StepProgress("fit") as progress:
        result, _, plots = fit_calibration_trial(args.trial_dir, args.out, args.plots, force=args.force,
                                                 progress=progress, s3_inverse=args.s3_inverse)
    print(format_fit_table(result.fit_table()))
    print(f"wrote {args.out}")
    for path in plots:
        print(f"wrote {path}")
    return 0
