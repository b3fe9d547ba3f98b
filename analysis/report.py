"""``report.md``: one page linking every table and figure, versions, inclusions and exclusions.

Nothing here computes results; it describes what :func:`analysis.pipeline.analyze`
wrote. The text carries no timestamp, so a re-run on the same data gives the
same report.
"""
from __future__ import annotations

__all__ = ["software_version", "write_report", "TABLE_SENTENCES", "figure_sentence"]

import math
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pandas as pd

from . import figures_catalog
from .metrics import TRANSIENT_FRACTION
from .published import CHANGE_TOLERANCE_POINTS, MEAN_TOLERANCE_FRACTION
from .sessions import Exclusion, SessionData
from .signals import ACCEL_WINDOW_S

TABLE_SENTENCES: dict[str, str] = {
    "trial_metrics": "One row per tracking or reaching trial with every metric (empty where a metric does not apply).",
    "condition_summary": "Mean and SD over participants (trials averaged per participant first) per condition and trajectory.",
    "study1_paired_tests": "Study 1 static vs dynamic model pairs: Shapiro-Wilk, then paired t or Wilcoxon, BH per trajectory (Section IV-A).",
    "study2_models": "Study 2 linear mixed models per metric and trajectory, with the selection of interaction and trial terms (Section V-A).",
    "study2_contrasts": "Study 2 pairwise condition contrasts with percent change vs no control and BH-adjusted p (Section V-B).",
    "replication": "Each number published in Sections IV-B and V-B beside this study's estimate.",
    "summary_md": "The results in the shape of the paper's results paragraphs (Markdown).",
    "summary_tex": "The same summary as LaTeX tables (booktabs).",
}

def software_version() -> str:
    """Installed version of the exosuit-studyrunner distribution (``0.0.0+source`` when not installed)."""
    try:
        return version("exosuit-studyrunner")
    except PackageNotFoundError:
        return "0.0.0+source"


def figure_sentence(stem: str) -> str:
    """One sentence saying what the figure ``stem`` shows (:func:`analysis.figures_catalog.figure_sentence`)."""
    return figures_catalog.figure_sentence(stem)


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _fmt(value: object) -> str:
    if isinstance(value, float):
        if not math.isfinite(value):
            return ""
        return f"{value:.3g}"
    return _cell(value)


def _header(data_dir: Path, sessions: list[SessionData], n_metric_rows: int, include_simulated: bool) -> list[str]:
    simulated = sum(s.simulated for s in sessions)
    return [
        "# Analysis report", "",
        f"Software: exosuit-studyrunner {software_version()} (analysis). Data: `{data_dir}`. "
        f"{len(sessions)} session(s) analysed ({simulated} simulated; simulated sessions "
        f"{'included on request' if include_simulated else 'excluded'}), {n_metric_rows} metric rows.",
        "",
        "Methods in brief: EMG band-pass 20-450 Hz (Butterworth, order 4 per edge, i.e. an 8th-order band-pass, applied forward and backward), 300 ms moving RMS, "
        "normalised to the session's MVC (Section V-A); lag at the cross-correlation peak over the period, "
        "NRMSE over the reference's peak-to-peak amplitude (Section IV-A); acceleration by a Savitzky-Golay "
        f"second derivative over {ACCEL_WINDOW_S:g} s; the first {TRANSIENT_FRACTION:.0%} of every tracking "
        "trial is discarded as start transient in every condition.",
    ]


def _tables(out_dir: Path, tables: dict[str, Path]) -> list[str]:
    lines = ["", "## Tables", ""]
    for key, path in tables.items():
        rel = path.relative_to(out_dir).as_posix()
        lines.append(f"- [{rel}]({rel}): {TABLE_SENTENCES.get(key, 'Table.')}")
    return lines


def _figure_link(out_dir: Path, files: dict[str, Path], label: str | None = None) -> str:
    """``[label](png) ([pdf](...), [data](...))``: a figure and its siblings, those that were written
    (the first of PNG, PDF, CSV is the link; ``label`` defaults to its path)."""
    rels = {kind: path.relative_to(out_dir).as_posix() for kind, path in files.items()}
    kinds = [kind for kind in ("png", "pdf", "csv") if kind in rels]
    main, siblings = kinds[0], kinds[1:]
    names = {"pdf": "pdf", "csv": "data"}
    tail = f" ({', '.join(f'[{names[k]}]({rels[k]})' for k in siblings)})" if siblings else ""
    return f"[{label or rels[main]}]({rels[main]}){tail}"


def _figures(out_dir: Path, figures: list[Path]) -> list[str]:
    """One line per figure; the figures drawn per session or per participant share one line per kind."""
    lines = ["", "## Figures", ""]
    by_stem: dict[Path, dict[str, Path]] = {}
    for path in figures:
        if path.suffix in (".png", ".pdf", ".csv"):
            by_stem.setdefault(path.with_suffix(""), {})[path.suffix[1:]] = path
    stems = sorted(by_stem)
    calibration = [p for p in stems if p.name.startswith("calibration_")]
    quality = [p for p in stems if p.name.startswith("quality_")]
    transfer = [p for p in stems if "_chirp_transfer_function_sub-" in p.name]
    bode = [p for p in stems if "_inverse_filter_bode_sub-" in p.name]
    grouped = {*calibration, *quality, *transfer, *bode}
    for stem in [p for p in stems if p not in grouped]:
        lines.append(f"- {_figure_link(out_dir, by_stem[stem])}: {figure_sentence(stem.name)}")
    for group, text in ((calibration, "Calibration loops u vs theta per participant and session, with the identified "
                                      "static maps when the models file loads (Fig. 4b): "),
                        (transfer, "Empirical transfer function of the calibration chirp (Welch, with coherence) "
                                   "beside the fitted P(z) of D3, per participant, one curve per pouch (Fig. 4b "
                                   "right): "),
                        (bode, "Bode plots of the inverse filter, F(z)P(z) against M(z), per participant, one "
                               "curve per pouch (Fig. 4c): "),
                        (quality, "Recording quality per participant and session (loop lateness and overruns, EMG "
                                  "spectrum per channel with the power line, pressure command vs measured): ")):
        if group:
            links = [_figure_link(out_dir, by_stem[stem], "sub-" + stem.name.split("_sub-", 1)[-1].replace("_", " "))
                     for stem in group]
            lines.append("- " + text + "; ".join(links) + ".")
    if not stems:
        lines.append("No figures were drawn.")
    return lines


def _sessions(sessions: list[SessionData], metrics: pd.DataFrame, mvc_sources: dict[str, str]) -> list[str]:
    lines = ["", "## Sessions included", "",
             "| study | participant | session | actuator | simulated | software | metric rows | MVC from |",
             "|---|---|---|---|---|---|---|---|"]
    counts = metrics.groupby("source").size() if not metrics.empty else pd.Series(dtype=int)
    for session in sorted(sessions, key=lambda s: s.rel):
        lines.append(
            f"| {_cell(session.study_id)} | {_cell(session.participant_id)} | {_cell(session.session_id)}"
            f"{' (partial: ' + session.manifest.status + ')' if session.partial else ''} | "
            f"{_cell(session.actuator)} | {session.simulated} | {_cell(session.manifest.software_version)} | "
            f"{int(counts.get(session.rel, 0))} | {_cell(mvc_sources.get(session.rel, ''))} |")
    return lines


def _exclusions(exclusions: list[Exclusion], notes: list[str]) -> list[str]:
    lines = ["", "## Excluded, incomplete or partly analysed", ""]
    if exclusions:
        lines += ["| what | folder | reason |", "|---|---|---|"]
        for item in sorted(exclusions, key=lambda e: (e.path, e.level, e.reason)):
            lines.append(f"| {item.level} | {_cell(item.path)} | {_cell(item.reason)} |")
    else:
        lines.append("Nothing was excluded.")
    if notes:
        lines += ["", "## Notes", ""] + [f"- {_cell(n)}" for n in notes]
    return lines


_REPLICATION_COLUMNS = ("study_id", "metric", "trajectory", "condition", "reference", "quantity", "published",
                        "published_p", "this_study", "this_p", "n_participants", "agrees", "reproduced", "source")


def _verdict(replication: pd.DataFrame) -> list[str]:
    """One line per study: how many published findings this study reproduces, and which it does not."""
    lines = []
    for study_id, rows in replication.groupby("study_id", sort=True):
        judged = rows.loc[rows["reproduced"].isin(["yes", "no"])]
        missed = judged.loc[judged["reproduced"] == "no"]
        line = (f"**{study_id}: {int((judged['reproduced'] == 'yes').sum())} of {len(judged)} published findings "
                f"reproduced**")
        if len(rows) > len(judged):
            line += f" ({len(rows) - len(judged)} without an estimate here)"
        if not missed.empty:
            line += "; not reproduced: " + ", ".join(
                f"{r.metric} {r.trajectory} " + (f"{r.condition}" + (f" vs {r.reference}" if r.reference else "")
                                                 if isinstance(r.condition, str) and r.condition
                                                 else r.quantity.replace("_", " "))
                for r in missed.itertuples())
        lines.append(f"- {_cell(line)}.")
    return lines


def _replication(replication: pd.DataFrame | None) -> list[str]:
    if replication is None or replication.empty:
        return []
    lines = ["", "## Replication of the published results", "",
             "Published value (Sections IV-B, V-B; `analysis/published_values.csv`) beside this study's "
             "estimate: percent changes and differences from the study 2 contrasts, means from the condition "
             "summary. `agrees`: same direction and significance (p < 0.05). `reproduced`: the verdict on "
             f"the finding: a change agrees and lies within {CHANGE_TOLERANCE_POINTS:g} percentage points of the "
             f"published one, a mean within {100 * MEAN_TOLERANCE_FRACTION:g} % of it (or on the published side "
             "of a bound), a slope or difference agrees.", "",
             *_verdict(replication), "",
             "| study | metric | trajectory | condition | vs | quantity | published | p | this study | p | n | agrees "
             "| reproduced | source |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, row in replication.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c]) for c in _REPLICATION_COLUMNS) + " |")
    return lines


def write_report(out_dir: Path, *, data_dir: Path, sessions: list[SessionData], exclusions: list[Exclusion],
                 tables: dict[str, Path], figures: list[Path], notes: list[str], metrics: pd.DataFrame,
                 replication: pd.DataFrame | None, include_simulated: bool,
                 mvc_sources: dict[str, str]) -> Path:
    """Write ``out_dir/report.md`` and return its path.

    Sections in order: header (software version, data folder, counts, methods in brief),
    tables, figures (each with its PDF and CSV; the calibration figures on one line),
    sessions included, exclusions and notes, and the replication table when there is one.
    """
    out_dir = Path(out_dir)
    lines = [
        *_header(data_dir, sessions, len(metrics), include_simulated),
        *_tables(out_dir, tables),
        *_figures(out_dir, figures),
        *_sessions(sessions, metrics, mvc_sources),
        *_exclusions(exclusions, notes),
        *_replication(replication),
    ]
    path = out_dir / "report.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    # a path that is not UTF-8 (a data folder named in another encoding) is written with backslash escapes
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", errors="backslashreplace")
    return path
