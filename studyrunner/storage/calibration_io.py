"""Read a calibration trial folder and turn it into a model file (Section III-B; DESIGN.md "Session data").

A calibration trial folder holds ``kin.tsv`` (tab-separated with a header,
at least the columns ``t``, ``u_kpa``, ``theta_deg``) and ``trial.json``
whose ``"segments"`` list names the loops and the chirp (file names from
:mod:`data_schema.layout`). The controller package does no I/O, so reading and
writing live here: the model file through :func:`data_schema.model_file.write_model_file`,
the fit plots through :func:`studyrunner.storage.fileio.write_figures`.
"""
from __future__ import annotations

__all__ = [
    "CalibrationRecording",
    "read_calibration_trial",
    "fit_calibration_trial",
    "REQUIRED_KIN_COLUMNS",
    "KIN_BOUNDS",
]

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from pydantic import ValidationError

from controller.identify import IdentificationResult, identify
from data_schema.channels import KIN_PHYSICAL_BOUNDS
from data_schema.layout import KIN_FILE, SIDECAR_FILE, figure_file_name
from data_schema.model_file import ModelFile, write_model_file
from data_schema.protocol import DEFAULT_S3_INVERSE
from data_schema.session import Segment

from ..errors import SessionStoreError
from .fileio import sha256_file, write_figures
from .guard import check_output_dir, check_output_file

REQUIRED_KIN_COLUMNS: tuple[str, ...] = ("t", "u_kpa", "theta_deg")
KIN_BOUNDS: dict[str, float] = {name: KIN_PHYSICAL_BOUNDS[name] for name in ("u_kpa", "theta_deg")}
"""Largest magnitude a calibration recording can physically hold (:data:`data_schema.channels.KIN_PHYSICAL_BOUNDS`:
no pneumatic pouch of the rig takes 10 bar, no wrist turns a full circle). Beyond it the file is damaged
or not a recording."""
MIN_INPUT_SPAN_KPA = 1.0
"""A calibration sweeps the user's pressure range (tens of kPa); an input that spans less is not one."""
CALIBRATION_KIND = "calibration"


@dataclass(frozen=True)
class CalibrationRecording:
    """The streams and segments of one calibration trial; ``sha256`` is of ``kin.tsv``."""

    trial_dir: Path
    t_s: np.ndarray
    u_kpa: np.ndarray
    theta_deg: np.ndarray
    segments: list[dict[str, Any]]
    sha256: str
    n_loops: int | None = None
    dt_s: float | None = None
    """The loop's period from ``trial.json`` (``1 / loop_rate_hz``), when it says."""


def _loop_count(sidecar: dict[str, Any]) -> int | None:
    """Number of loops the calibration ran: ``reference.loops`` (as the runner writes it) or
    ``trial.details.loops``; None when neither says (identify then expects loop1..loop4)."""
    trial = sidecar.get("trial")
    for holder in (sidecar.get("reference"), trial.get("details") if isinstance(trial, dict) else None):
        loops = holder.get("loops") if isinstance(holder, dict) else None
        if isinstance(loops, int) and not isinstance(loops, bool):
            return loops
    return None


def _check_bounds(kin_path: Path, columns: dict[str, np.ndarray]) -> None:
    """Refuse values beyond :data:`KIN_BOUNDS` and an input narrower than :data:`MIN_INPUT_SPAN_KPA`
    (non-finite values are the identification's to locate, by segment)."""
    for name, bound in KIN_BOUNDS.items():
        values = columns[name]
        beyond = np.isfinite(values) & (np.abs(values) > bound)
        if beyond.any():
            first = int(np.argmax(beyond))
            raise SessionStoreError(f"{kin_path}: {name} is {values[first]:.6g} in row {first + 1}, beyond the "
                                    f"physical bound of +-{bound:g} (a damaged file, or not a calibration recording)")
    u_kpa = columns["u_kpa"][np.isfinite(columns["u_kpa"])]
    span_kpa = float(np.ptp(u_kpa)) if u_kpa.size else 0.0
    if span_kpa < MIN_INPUT_SPAN_KPA:
        raise SessionStoreError(f"{kin_path}: u_kpa spans only {span_kpa:.3g} kPa; a calibration sweeps the "
                                f"pressure range (at least {MIN_INPUT_SPAN_KPA:g} kPa)")


def _check_kind(sidecar_path: Path, sidecar: Any) -> None:
    """Refuse a ``trial.json`` whose block kind or reference kind says it is not a calibration."""
    if not isinstance(sidecar, dict):
        raise SessionStoreError(f"{sidecar_path}: is not a JSON object")
    trial, reference = sidecar.get("trial"), sidecar.get("reference")
    for where, holder in (("trial.kind", trial), ("reference.kind", reference)):
        kind = holder.get("kind") if isinstance(holder, dict) else None
        if kind is not None and kind != CALIBRATION_KIND:
            raise SessionStoreError(f"{sidecar_path}: not a calibration trial ({where} is {kind!r})")


def read_calibration_trial(trial_dir: str | Path) -> CalibrationRecording:
    """Read ``kin.tsv`` and the segments of ``trial.json``; problems raise :class:`SessionStoreError`."""
    trial_dir = Path(trial_dir)
    kin_path, sidecar_path = trial_dir / KIN_FILE, trial_dir / SIDECAR_FILE
    for path in (kin_path, sidecar_path):
        if not path.is_file():
            raise SessionStoreError(
                f"{path}: not found (a calibration trial folder holds {KIN_FILE} and {SIDECAR_FILE})"
            )
    try:
        kin = pd.read_csv(kin_path, sep="\t")
    except (OSError, ValueError, pd.errors.ParserError) as error:
        raise SessionStoreError(f"{kin_path}: cannot read: {error}") from error
    missing = [c for c in REQUIRED_KIN_COLUMNS if c not in kin.columns]
    if missing:
        raise SessionStoreError(f"{kin_path}: missing column(s) {missing} (has {list(kin.columns)})")
    try:
        columns = {c: pd.to_numeric(kin[c], errors="raise").to_numpy(dtype=float) for c in REQUIRED_KIN_COLUMNS}
    except (TypeError, ValueError) as error:
        raise SessionStoreError(f"{kin_path}: non-numeric values: {error}") from error
    _check_bounds(kin_path, columns)

    try:
        sidecar = json.loads(sidecar_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise SessionStoreError(f"{sidecar_path}: cannot read: {error}") from error
    _check_kind(sidecar_path, sidecar)
    if not isinstance(sidecar.get("segments"), list):
        raise SessionStoreError(f"{sidecar_path}: has no 'segments' list")
    try:
        segments = [Segment.model_validate(s).model_dump() for s in sidecar["segments"]]
    except ValidationError as error:
        raise SessionStoreError(f"{sidecar_path}: invalid segment: {error.errors()[0]['msg']}") from error
    n_loops = _loop_count(sidecar)
    return CalibrationRecording(
        trial_dir=trial_dir,
        t_s=columns["t"],
        u_kpa=columns["u_kpa"],
        theta_deg=columns["theta_deg"],
        segments=segments,
        sha256=sha256_file(kin_path),
        n_loops=n_loops,
        dt_s=_loop_period(sidecar),
    )


def _loop_period(sidecar: dict[str, Any]) -> float | None:
    rate = sidecar.get("loop_rate_hz")
    return 1.0 / float(rate) if isinstance(rate, int | float) and rate > 0 else None


def _identify_quietly(recording: CalibrationRecording, progress=None,
                      s3_inverse: str = DEFAULT_S3_INVERSE) -> IdentificationResult:
    """Run the identification with numpy's floating-point warnings silenced: data it cannot
    fit ends in one :class:`~controller.errors.IdentificationError`, not a page of warnings."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", np.exceptions.RankWarning)
        try:
            return identify(recording.t_s, recording.u_kpa, recording.theta_deg, recording.segments,
                            n_loops=recording.n_loops, dt_s=recording.dt_s, progress=progress,
                            s3_inverse=s3_inverse)
        except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as error:
            raise SessionStoreError(f"{recording.trial_dir / KIN_FILE}: the models cannot be identified from "
                                    f"this recording (numerical failure: {error})") from error


def fit_calibration_trial(
    trial_dir: str | Path, out_path: str | Path, plots_dir: str | Path | None = None, *, force: bool = False,
    progress: Callable[[str], None] | None = None, s3_inverse: str = DEFAULT_S3_INVERSE,
) -> tuple[IdentificationResult, ModelFile, list[Path]]:
    """Identify S1-D3 from a calibration trial, write the model file and (optionally) the fit plots.

    The outputs are checked before the identification runs and the plots again
    once their names are known (:mod:`studyrunner.storage.guard`: never over an
    input, into a session folder or over an existing file unless ``force``;
    :class:`~studyrunner.errors.OutputRefusedError`). Nothing is written when
    identification fails (the :class:`~controller.errors.IdentificationError`
    propagates). The model file is written last and atomically. Returns the
    result, the model file and the plot paths. ``progress`` gets one line per stage;
    ``s3_inverse`` how S3 and D3 invert their Preisach map (:func:`controller.identify.identify`).
    """
    say = progress or (lambda _text: None)
    check_output_file(out_path, force=force)
    if plots_dir is not None:
        check_output_dir(plots_dir, force=force)
    say(f"reading {Path(trial_dir) / KIN_FILE}")
    recording = read_calibration_trial(trial_dir)
    result = _identify_quietly(recording, progress, s3_inverse)
    model_file = result.to_model_file(recording.sha256)
    plots: list[Path] = []
    if plots_dir is not None:
        say(f"drawing the fit plots into {plots_dir}")
        figures = result.figures()
        for name in figures:
            check_output_file(Path(plots_dir) / figure_file_name(name), force=force)
        try:
            plots = write_figures(figures, Path(plots_dir))
        except OSError as error:
            raise SessionStoreError(f"{error.filename or plots_dir}: cannot write the fit plots: "
                                    f"{error.strerror or error}") from error
    write_model_file(model_file, out_path)
    return result, model_file, plots
