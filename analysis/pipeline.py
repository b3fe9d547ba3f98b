"""``analyze``: session folders in, the paper's tables, figures and a report out (Sections IV-V).

Layout written under ``out_dir``::

    tables/trial_metrics.csv          one row per tracking / reaching trial
    tables/condition_summary.csv      mean +- SD over participants per condition and trajectory
    tables/study2_normalised_*.csv    study 2 conditions over each participant's no control (Section V-B)
    tables/study1_paired_tests.csv    Section IV-A tests (analysis.stats)
    tables/study2_models.csv          Section V-A mixed models (analysis.mixed)
    tables/study2_contrasts.csv       Section V-B contrasts (analysis.mixed)
    tables/replication.csv            published vs this study (shipped protocols only)
    tables/summary.md, summary.tex    results in the shape of the paper's paragraphs
    figures/<stem>.{csv,png,pdf}      Figs. 2b, 4b, 5-8, metrics by trial number, one quality figure
                                      per session (names: analysis.figures_catalog); the CSV always,
                                      the PNG and PDF as ``figure_formats`` asks (both by default)
    report.md                         links, versions, sessions included and excluded
    .analysis-results                 marks the folder as this command's (RESULTS_MARKER)

Study 1 and study 2 statistics run per (study, actuator): the paired tests
would otherwise average small- and large-pouch trials of one trajectory.
Re-running on the same input rewrites identical CSV bytes.
"""
from __future__ import annotations

import shutil
from functools import partial

__all__ = ["AnalysisResult", "analyze", "per_group", "RESULTS_MARKER", "RESULT_ENTRIES"]

from collections.abc import Callable
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from . import (
    figures,
    figures_identification,
    figures_study1,
    figures_study2,
    figures_trials,
    trace_figures,
)
from .columns import STUDY1_COLUMNS, STUDY2_CONTRAST_COLUMNS, STUDY2_MODEL_COLUMNS
from .errors import AnalysisError, NoSessionsError
from .lmm_fit import check_inference
from .metrics import TABLE_COLUMNS, MetricsTable, metrics_table
from .mixed import study2_tables
from .normalised import normalised_tables
from .parallel import resolve_jobs, worker_pool
from .published import REPLICATION_COLUMNS, SHIPPED_STUDIES, replication_table
from .report import write_report
from .sessions import METRIC_KINDS, Exclusion, SessionData, load_sessions
from .stats import study1_paired_tests
from .tables import condition_summary, study_rows, summary_latex, summary_markdown, write_csv
from .work import SessionPass, draw_quality, session_pass

ProgressCallback = Callable[[str], None]
"""``progress(message)``: one short line per step (``"figure 3/12 Fig. 6 study2_assistance"``); the
library never prints, the caller decides how to show it."""

RESULTS_MARKER = ".analysis-results"
"""A file ``analyze`` leaves in every results folder it writes: a folder holding it is one whose
:data:`RESULT_ENTRIES` a re-run may replace (the command line refuses other folders without --force)."""
RESULT_ENTRIES = ("tables", "figures", "report.md")
"""What ``analyze`` writes in its results folder and clears there before writing anew."""

EARLY_AHEAD = 3
"""Drawings handed to each worker before the statistics run in this process; the rest, and the figures
that need the statistics first, follow once they are done."""

GROUP_COLUMNS = ["study", "simulated", "actuator"]
"""Each group is analysed on its own: a dry run is never pooled with a real session."""


@dataclass
class AnalysisResult:
    """What ``analyze`` wrote and what it left out."""

    out_dir: Path
    report: Path
    tables: dict[str, Path]
    figures: list[Path]
    sessions: list[SessionData]
    exclusions: list[Exclusion]
    metrics: pd.DataFrame
    notes: list[str] = field(default_factory=list)

    @property
    def report_path(self) -> Path:
        """Same as ``report`` (the name studyrunner's demo command uses)."""
        return self.report


def per_group(rows: pd.DataFrame, function, columns: tuple[str, ...]) -> list[pd.DataFrame]:
    """Run a statistics function per (study, simulated, actuator) and prefix those columns."""
    outputs: list[list[pd.DataFrame]] = []
    for keys, group in rows.groupby(GROUP_COLUMNS, sort=True):
        result = function(group.drop(columns=list(GROUP_COLUMNS) + ["trial_index", "source"]))
        frames = list(result) if isinstance(result, tuple) else [result]
        for frame in frames:
            for name, value in reversed(list(zip(GROUP_COLUMNS, keys, strict=True))):
                frame.insert(0, name, value)
        outputs.append(frames)
    if not outputs:
        return []
    return [pd.concat([o[k] for o in outputs], ignore_index=True) for k in range(len(outputs[0]))]


def _empty(columns: tuple[str, ...]) -> pd.DataFrame:
    return pd.DataFrame(columns=[*GROUP_COLUMNS, *columns])


def analyze(data_dir: Path | str, out_dir: Path | str, *, include_simulated: bool = False,
            include_partial: bool = False, inference: str = "satterthwaite",
            progress: ProgressCallback | None = None, jobs: int | None = None,
            figure_formats: tuple[str, ...] = figures.FIGURE_FORMATS) -> AnalysisResult:
    """Analyse every complete session under ``data_dir`` into ``out_dir`` (see the module docstring).

    ``include_partial``: also sessions that stopped early, with their complete trials only (the
    report lists the session as partial and every trial left out; by default such a session is
    excluded, and listed).

    ``inference``: how the study-2 mixed models' contrasts and coefficients are tested:
    ``"satterthwaite"`` (t with Satterthwaite degrees of freedom, as R lmerTest) or ``"wald"``
    (normal z); :data:`analysis.lmm_fit.INFERENCE_METHODS`.

    ``jobs``: worker processes that read the streams, compute the metrics and draw the figures
    (default: one per core, :func:`analysis.parallel.default_jobs`; 1 runs everything in this
    process). The results do not depend on it, to the last byte of every table.

    ``figure_formats``: which of :data:`analysis.figures.FIGURE_FORMATS` each figure is rendered
    in beside its CSV (an empty tuple: the CSVs only, which skips most of the drawing time; every
    figure's content is the same either way).

    Raises :class:`~analysis.errors.NoSessionsError` (or its subclass
    ``SimulatedOnlyError``) when nothing can be analysed, and
    :class:`~analysis.errors.AnalysisError` when ``out_dir`` cannot be
    written; everything skipped on the way is listed in ``report.md`` with
    its reason.
    """
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    workers = resolve_jobs(jobs)
    check_inference(inference)
    formats = figures.check_figure_formats(figure_formats)
    try:
        with figures.figure_formats(formats):
            return _analyze(data_dir, out_dir, _Options(include_simulated, include_partial, inference, formats),
                            progress or (lambda message: None), workers)
    except OSError as error:
        where = error.filename or out_dir
        raise AnalysisError(f"cannot write results to {where}: {error.strerror or error}") from error


@dataclass(frozen=True)
class _Options:
    include_simulated: bool
    include_partial: bool
    inference: str
    figure_formats: tuple[str, ...]


class _Drawing(Executor):
    """``pool`` whose calls render their figures in ``formats`` (a worker has its own context)."""

    def __init__(self, pool: Executor, formats: tuple[str, ...]) -> None:
        self._pool, self._formats = pool, formats

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        return self._pool.submit(figures.drawn_as, self._formats, fn, *args, **kwargs)


def _refuse_pooled_kinds(sessions: list[SessionData], data_dir: Path) -> None:
    """Real and simulated sessions of one study are analysed into separate results.

    The statistics are fitted per (study, simulated, actuator) (:data:`GROUP_COLUMNS`), but the
    condition means of ``summary.md``, the figures and the replication table are per study: with
    both kinds under ``--include-simulated`` they would pool real people with simulated ones.
    """
    kinds: dict[str, set[bool]] = {}
    for session in sessions:
        kinds.setdefault(str(session.study_id), set()).add(bool(session.simulated))
    mixed = sorted(study for study, seen in kinds.items() if len(seen) == 2)
    if mixed:
        raise AnalysisError(
            f"{data_dir} holds real and simulated sessions of {', '.join(mixed)}: their means, figures and "
            "replication would pool real and simulated participants; analyse the simulated sessions from a "
            "folder of their own")


def _analyze(data_dir: Path, out_dir: Path, options: _Options, step: ProgressCallback,
             workers: int) -> AnalysisResult:
    step("sessions: searching")
    sessions, exclusions = load_sessions(data_dir, include_simulated=options.include_simulated,
                                         include_partial=options.include_partial)
    step(f"sessions: {len(sessions)} found")
    _refuse_pooled_kinds(sessions, data_dir)
    with worker_pool(workers) as workers_pool:
        pool = _Drawing(workers_pool, options.figure_formats)
        passes = _session_passes(pool, sessions, step)
        table = metrics_table(sessions, parts=[p.metrics for p in passes])
        exclusions = exclusions + table.exclusions
        if table.frame.empty:
            reasons = "; ".join(f"{e.path}: {e.reason}" for e in exclusions[:3]) or "no tracking or reaching trials"
            raise NoSessionsError(f"no tracking or reaching trial under {data_dir} could be analysed: {reasons}")
        _clear_previous_results(out_dir)
        tables_dir, figures_dir = out_dir / "tables", out_dir / "figures"
        early = _early_tasks(_figure_calls(table, sessions, None, figures_dir), passes, sessions, figures_dir)
        futures = _submit(pool, early[:EARLY_AHEAD * workers])  # the workers draw while statistics run here
        stats = _statistics(table.frame, tables_dir, step, options.inference)
        calls = _figure_calls(table, sessions, stats.inputs, figures_dir)
        futures |= _submit(pool, [((k, j), *call) for k, (_, entry, needs_none) in enumerate(calls)
                                  if not needs_none for j, call in enumerate(entry)])
        futures |= _submit(pool, early[EARLY_AHEAD * workers:])
        figure_paths, notes = _collect_figures(calls, futures, passes, sessions, step)
    step("report")
    report = write_report(out_dir, data_dir=data_dir, sessions=sessions, exclusions=exclusions, tables=stats.written,
                          figures=figure_paths, notes=notes, metrics=table.frame, replication=stats.replication,
                          include_simulated=options.include_simulated, mvc_sources=table.mvc_sources)
    return AnalysisResult(out_dir=out_dir, report=report, tables=stats.written, figures=figure_paths,
                          sessions=sessions, exclusions=exclusions, metrics=table.frame, notes=notes)


def _session_passes(pool: Executor, sessions: list[SessionData], step: ProgressCallback) -> list[SessionPass]:
    """Every session's :func:`~analysis.work.session_pass`, in session order (progress per trial)."""
    futures = [pool.submit(session_pass, session) for session in sessions]
    total = sum(len(s.trials_of(*METRIC_KINDS)) for s in sessions)
    passes: list[SessionPass] = []
    done = 0
    for future in futures:
        passes.append(future.result())
        for rel in passes[-1].metrics.done:
            done += 1
            step(f"metrics {done}/{total} {rel}")
    return passes


@dataclass
class _Statistics:
    written: dict[str, Path]
    inputs: tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]
    """``(summary, study 1 tests, study 2 contrasts)``: what the study figures draw."""
    replication: pd.DataFrame | None


def _statistics(metrics: pd.DataFrame, tables_dir: Path, step: ProgressCallback, inference: str) -> _Statistics:
    """Every table of ``tables/`` (Sections IV-A, V-A, V-B and the replication)."""
    written: dict[str, Path] = {}
    step("statistics 1/2 study 1 paired tests")
    written["trial_metrics"] = write_csv(metrics[list(TABLE_COLUMNS)], tables_dir / "trial_metrics.csv")
    summary = condition_summary(metrics)
    written["condition_summary"] = write_csv(summary, tables_dir / "condition_summary.csv")
    people, normalised = normalised_tables(study_rows(metrics, 2))
    written["study2_normalised_participants"] = write_csv(people, tables_dir / "study2_normalised_participants.csv")
    written["study2_normalised_summary"] = write_csv(normalised, tables_dir / "study2_normalised_summary.csv")
    study1 = per_group(study_rows(metrics, 1), study1_paired_tests, STUDY1_COLUMNS)
    tests1 = study1[0] if study1 else _empty(STUDY1_COLUMNS)
    written["study1_paired_tests"] = write_csv(tests1, tables_dir / "study1_paired_tests.csv")
    step("statistics 2/2 study 2 mixed models")
    study2 = per_group(study_rows(metrics, 2), partial(study2_tables, inference=inference), STUDY2_MODEL_COLUMNS)
    models2 = study2[0] if study2 else _empty(STUDY2_MODEL_COLUMNS)
    contrasts2 = study2[1] if study2 else _empty(STUDY2_CONTRAST_COLUMNS)
    written["study2_models"] = write_csv(models2, tables_dir / "study2_models.csv")
    written["study2_contrasts"] = write_csv(contrasts2, tables_dir / "study2_contrasts.csv")
    if set(SHIPPED_STUDIES) & set(metrics["study"]):
        replication = replication_table(summary, contrasts2, models2)
        written["replication"] = write_csv(replication[list(REPLICATION_COLUMNS)], tables_dir / "replication.csv")
    else:
        replication = None
    written["summary_md"] = tables_dir / "summary.md"
    written["summary_md"].write_text(summary_markdown(summary, tests1, models2, contrasts2), encoding="utf-8")
    written["summary_tex"] = tables_dir / "summary.tex"
    written["summary_tex"].write_text(summary_latex(summary, contrasts2), encoding="utf-8")
    return _Statistics(written, (summary, tests1, contrasts2), replication)


FigureCall = tuple[Callable[..., list[Path]], tuple]
"""A drawing function of the figure modules and its arguments (both picklable, for a worker)."""


def _figure_calls(table: MetricsTable, sessions: list[SessionData],
                  stats: tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame] | None,
                  out: Path) -> list[tuple[str, list[FigureCall], bool]]:
    """(progress name, drawing calls, whether it needs no statistics) of every study figure, study 1's
    (Figs. 4b right and 4c, one call per participant, then Figs. 5a-b) then study 2's, then Fig. 2b.
    Without ``stats`` only the ``early`` entries are usable."""

    summary, tests1, contrasts2 = stats if stats is not None else (None, None, None)
    metrics = table.frame
    calls: list[tuple[str, list[FigureCall], bool]] = []
    for study in sorted(study_rows(metrics, 1)["study"].unique()):
        people = figures_identification.participant_sessions(sessions, study)
        calls.append((f"Fig. 4b right {study}", [(figures_identification.fig4b_chirp_transfer, (group, out, study))
                                                 for group in people], True))
        calls.append((f"Fig. 4c {study}", [(figures_identification.fig4c_inverse_filter, (group, out, study))
                                           for group in people], True))
        calls.append((f"Fig. 5a {study}", [(figures_study1.fig5a_model_comparison,
                                            (summary, tests1, metrics, out, study))], False))
        calls.append((f"Fig. 5b {study}", [(figures_study1.fig5b_pouch_comparison,
                                            (summary, tests1, metrics, out, study))], False))
    for study in sorted(study_rows(metrics, 2)["study"].unique()):
        calls.append((f"Fig. 6 {study}", [(figures_study2.fig6_acceleration,
                                           (summary, contrasts2, metrics, out, study))], False))
        calls.append((f"Fig. 7 {study}", [(figures_study2.fig7_assistance_change,
                                           (contrasts2, metrics, out, study))], False))
        examples = [(trace_figures.fig7_examples, (table, sessions, out, study, [trajectory]))
                    for trajectory in trace_figures.example_trajectories(table, study)]
        calls.append((f"Fig. 7 examples {study}", examples, True))
        calls.append((f"Fig. 8 {study}", [(figures_study2.fig8_reaching,
                                           (summary, contrasts2, metrics, out, study))], False))
        calls.append((f"Fig. 8a {study}", [(trace_figures.fig8a_example, (table, sessions, out, study))], True))
        for content in figures_trials.TRIAL_FIGURES:
            calls.append((f"{content} {study}", [(figures_trials.metrics_by_trial, (metrics, out, study, content))],
                          True))
    calls.append(("Fig. 2b design study", [(figures.design_study, (out,))], True))
    return calls


Task = tuple[tuple, Callable[..., object], tuple]
"""``(key, function, arguments)`` of one drawing call; the key finds its result again."""
_FIRST = {figures_trials.metrics_by_trial: 0, trace_figures.fig7_examples: 1, draw_quality: 2,
          trace_figures.draw_calibration_plot: 3}
"""The slowest drawings go to the workers first, so none is left alone at the end."""


def _early_tasks(calls: list[tuple[str, list[FigureCall], bool]], passes: list[SessionPass],
                 sessions: list[SessionData], out: Path) -> list[Task]:
    """Every drawing that needs no statistics: the ``early`` study figures, each calibration figure and
    each quality figure, slowest first (:data:`_FIRST`)."""
    tasks: list[Task] = [((k, j), *call) for k, (_, entry, needs_none) in enumerate(calls) if needs_none
                         for j, call in enumerate(entry)]
    plots = [plot for one in passes for plot in one.calibration]
    tasks += [(("calibration", i), trace_figures.draw_calibration_plot, (plot, out)) for i, plot in enumerate(plots)]
    tasks += [(("quality", i), draw_quality, (session, out, one.quality))
              for i, (session, one) in enumerate(zip(sessions, passes, strict=True)) if one.quality is not None]
    return sorted(tasks, key=lambda task: _FIRST.get(task[1], len(_FIRST)))


def _submit(pool: Executor, tasks: list[Task]) -> dict[tuple, Future]:
    return {key: pool.submit(function, *args) for key, function, args in tasks}


def _collect_figures(calls: list[tuple[str, list[FigureCall], bool]], futures: dict[tuple, Future],
                     passes: list[SessionPass], sessions: list[SessionData],
                     step: ProgressCallback) -> tuple[list[Path], list[str]]:
    """Every figure's paths and notes in the order of the sequential pipeline, whichever worker drew it."""
    paths: list[Path] = []
    notes: list[str] = []
    total = len(calls) + 2
    for k, (name, entry, _) in enumerate(calls):
        step(f"figure {k + 1}/{total} {name}")
        made = [path for j in range(len(entry)) for path in futures[(k, j)].result()]
        if not made:
            notes.append(f"{name}: not drawn (no data for it)")
        paths += made
    step(f"figure {total - 1}/{total} calibration")
    plots = [plot for one in passes for plot in one.calibration]
    paths += [path for i in range(len(plots)) for path in futures[("calibration", i)].result()]
    notes += trace_figures.calibration_notes(plots)
    step(f"figure {total}/{total} session quality ({len(sessions)} sessions)")
    for i, (session, one) in enumerate(zip(sessions, passes, strict=True)):
        step(f"quality {i + 1}/{len(sessions)} {session.rel}")
        drawn = futures[("quality", i)].result() if ("quality", i) in futures else one.quality_error
        if isinstance(drawn, str):
            notes.append(f"{session.rel}: quality figure not drawn: {drawn}")
        else:
            paths += drawn
    return paths, notes


def _clear_previous_results(out_dir: Path) -> None:
    """Remove what an earlier analysis wrote here, so no stale table or figure survives a re-run,
    and mark the folder as this command's (:data:`RESULTS_MARKER`).

    Only this package's own outputs are removed (:data:`RESULT_ENTRIES`).
    """
    try:
        if out_dir.is_dir():
            for name in RESULT_ENTRIES:
                entry = out_dir / name
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                elif entry.exists() or entry.is_symlink():
                    entry.unlink()
    except OSError as error:
        raise AnalysisError(f"cannot clear the previous results in {out_dir}: {error.strerror}") from error
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / RESULTS_MARKER).write_text("written by studyrunner analyze: tables/, figures/ and report.md "
                                          "here are replaced on every run\n", encoding="utf-8")
