"""Figure plumbing shared by the result figures (Figs. 2b, 5-8): saving, bars with marks, participants' points.

Every figure is a ``<stem>.csv`` holding exactly the numbers drawn, plus
``<stem>.png`` and ``<stem>.pdf`` (the formats rendered are an option of the analysis,
:func:`figure_formats`: the CSV is always written); stems and titles come from
:mod:`analysis.figures_catalog`. Output is reproducible: fixed metadata
(no dates; ``SOURCE_DATE_EPOCH`` pinned while saving), fixed sizes, margins
and fonts, sorted rows. Figures are ``matplotlib.figure.Figure`` objects drawn
directly (no pyplot, no global backend), so nothing global accumulates and no
window opens.

Bar figures show each participant's value as a point on its bar (their trials
averaged first, as the bars' mean +- SD is over those values), and join a
participant's points across the conditions of one group, since every design
here is paired (each participant ran every condition). Their CSVs hold both:
rows with ``layer`` ``bar`` (what the bar shows) and ``participant`` (one point).
Legends list only the conditions that were run.

Significance marks come from the statistics tables: ``*``/``**``/``***`` for
p_bh < 0.05/0.01/0.001. Study 1: a bracket over a static/dynamic pair (paired
test of Section IV-A). Study 2: a coloured mark at a bar's end for its
contrast with no control, a black bracket across the static and dynamic bars
for dynamic - static (as in Figs. 6-8). The figures themselves are in
:mod:`analysis.figures_study1`, :mod:`analysis.figures_study2` and
:mod:`analysis.figures_trials`.
"""
from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from controller import design_study as _design

from .columns import trajectory_sort_key
from .errors import AnalysisError
from .figures_catalog import figure_title
from .normalised import PARTICIPANT_KEYS, participant_changes, participant_means
from .tables import significance_mark, write_csv

__all__ = [
    "FIGURE_FORMATS",
    "check_figure_formats",
    "figure_formats",
    "drawn_as",
    "PNG_METADATA",
    "PDF_METADATA",
    "CONDITION_COLORS",
    "PARTICIPANT_KEYS",
    "new_figure",
    "save_figure",
    "design_study",
    "trajectories_of",
    "pick",
    "value_of",
    "participant_means",
    "participant_changes",
    "draw_participants",
    "with_layers",
    "Marks",
    "legend_below",
]

PNG_METADATA = {"Software": "exosuit-studyrunner analysis"}
PDF_METADATA = {"Creator": "exosuit-studyrunner analysis", "Producer": "exosuit-studyrunner analysis",
                "CreationDate": None, "ModDate": None}
PNG_OPTIONS = {"compress_level": 1}
"""zlib's fastest level: the same pixels, a few percent larger files, a third less encoding time."""
DPI = 150
FIGURE_FORMATS = ("png", "pdf")
"""The formats a figure can be rendered in, in the order they are written (all by default)."""
_FORMATS: ContextVar[tuple[str, ...]] = ContextVar("figure_formats", default=FIGURE_FORMATS)
CONDITION_COLORS = {"none": "0.55", "static": "#1f77b4", "dynamic": "#d62728", "dynamic_nolpv": "#ff7f0e"}


@contextmanager
def _fixed_dates():
    """Pin ``SOURCE_DATE_EPOCH`` while saving so PDFs carry no wall-clock date."""
    old = os.environ.get("SOURCE_DATE_EPOCH")
    os.environ["SOURCE_DATE_EPOCH"] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("SOURCE_DATE_EPOCH", None)
        else:
            os.environ["SOURCE_DATE_EPOCH"] = old


def new_figure(width_in: float, height_in: float) -> Figure:
    """A new figure. Margins are fixed in inches by :func:`save_figure`
    (a layout engine would cost most of the drawing time and adds nothing here)."""
    return Figure(figsize=(width_in, height_in))


def check_figure_formats(formats: Iterable[str]) -> tuple[str, ...]:
    """``formats`` checked against :data:`FIGURE_FORMATS` and put in its order (empty: CSVs only)."""
    if isinstance(formats, str):
        raise AnalysisError(f"figure formats must be a list of names, got the string {formats!r}")
    wanted = list(formats)
    unknown = sorted(set(wanted) - set(FIGURE_FORMATS))
    if unknown:
        raise AnalysisError(f"unknown figure format(s) {', '.join(map(repr, unknown))}: choose from "
                            f"{', '.join(FIGURE_FORMATS)}")
    return tuple(f for f in FIGURE_FORMATS if f in wanted)


@contextmanager
def figure_formats(formats: Iterable[str]) -> Iterator[tuple[str, ...]]:
    """While active, figures saved in this context are rendered in ``formats`` only (checked)."""
    token = _FORMATS.set(check_figure_formats(formats))
    try:
        yield _FORMATS.get()
    finally:
        _FORMATS.reset(token)


def drawn_as(formats: tuple[str, ...], function: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``function(*args, **kwargs)`` with its figures rendered in ``formats`` (for worker processes)."""
    with figure_formats(formats):
        return function(*args, **kwargs)


def _save_png_pdf(fig: Figure, out_dir: Path, stem: str, dpi: float | str) -> list[Path]:
    """``<stem>.png`` and ``<stem>.pdf`` (those of :func:`figure_formats`) with the fixed metadata and
    no dates; returns their paths."""
    paths = []
    with _fixed_dates():
        for kind in _FORMATS.get():
            path = out_dir / f"{stem}.{kind}"
            if kind == "png":
                fig.savefig(path, dpi=dpi, metadata=PNG_METADATA, pil_kwargs=PNG_OPTIONS)
            else:
                fig.savefig(path, metadata=PDF_METADATA)
            paths.append(path)
    return paths


def save_figure(fig: Figure, data: pd.DataFrame, out_dir: Path, stem: str, *, bottom_in: float = 0.55) -> list[Path]:
    """Write ``<stem>.csv`` (the data drawn), ``<stem>.png`` and ``<stem>.pdf`` (:func:`figure_formats`);
    returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [write_csv(data, out_dir / f"{stem}.csv")]
    width_in, height_in = fig.get_size_inches()
    fig.subplots_adjust(left=min(0.4, 0.75 / width_in), right=1.0 - 0.15 / width_in,
                        bottom=min(0.45, bottom_in / height_in), top=1.0 - 0.5 / height_in, wspace=0.45, hspace=0.35)
    return paths + _save_png_pdf(fig, out_dir, stem, DPI)


def design_study(out_dir: Path, **params: Any) -> list[Path]:
    """Fig. 2b: the frequency-domain design study of Section II-C (Eq. 10), from ``controller.design_study``.

    Writes ``fig2b_effort_response.csv`` (the numbers drawn, 10 significant digits), ``.png``
    and ``.pdf`` (at the figure's own dpi) into ``out_dir``; returns the three paths, CSV first.
    ``params`` go to :func:`controller.design_study.effort_response`; they are checked before
    anything is written (ModelError). File-system errors propagate as OSError.
    """
    table, fig = _design.design_study(**params)
    for ax in fig.axes[:1]:
        ax.set_title(figure_title("effort_response", ax.get_title()), fontsize=ax.title.get_fontsize())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / f"{_design.FILE_STEM}.csv"
    table.to_csv(csv_path, index=False, float_format="%.10g")
    return [csv_path, *_save_png_pdf(fig, out, _design.FILE_STEM, "figure")]


# --- selecting -----------------------------------------------------------------------

def trajectories_of(frame: pd.DataFrame) -> list[str]:
    """The frame's trajectories in the tables' order (sine by frequency, triangle by speed, reaching)."""
    return sorted(frame["trajectory"].astype(str).unique(), key=trajectory_sort_key)


def pick(frame: pd.DataFrame | None, **where) -> pd.DataFrame:
    """Rows where every ``column == value`` (no rows, the columns kept, when a column is missing)."""
    if frame is None:
        return pd.DataFrame()
    mask = np.ones(len(frame), dtype=bool)
    for column, value in where.items():
        if column not in frame.columns:
            return frame.iloc[0:0]
        mask &= (frame[column] == value).to_numpy()
    return frame.loc[mask]


def value_of(frame: pd.DataFrame | None, column: str, **where) -> float:
    """``column`` of the first row :func:`pick` finds, NaN when none."""
    chosen = pick(frame, **where)
    if chosen.empty or column not in chosen.columns:
        return math.nan
    value = chosen.iloc[0][column]
    return float(value) if value is not None and value == value else math.nan


def _finite(value: float) -> float:
    return float(value) if value is not None and math.isfinite(value) else 0.0


# --- participants ----------------------------------------------------------------------

def draw_participants(marks: Marks, points: pd.DataFrame, x: list[float], join: list[str]) -> None:
    """Each participant's values as points at ``x`` (their bars), joined within each ``join`` group.

    ``join`` names the columns of one paired comparison (``participant`` and, say,
    ``trajectory``): that participant's points there are joined left to right.
    """
    if points.empty:
        return
    drawn = points.assign(_x=x).dropna(subset=["value"])
    for _, group in drawn.groupby(join, sort=True):
        group = group.sort_values("_x")
        marks.ax.plot(group["_x"], group["value"], color="0.15", lw=0.6, alpha=0.7, marker="o", ms=3.2,
                      mfc="white", mew=0.8, zorder=3)
    marks.points(drawn["_x"], drawn["value"])


def with_layers(bars: pd.DataFrame, points: pd.DataFrame) -> pd.DataFrame:
    """One CSV for a bar figure: its bars (``layer`` ``bar``) then each participant's point (``participant``)."""
    frames = [bars.assign(layer="bar")]
    if not points.empty:
        frames.append(points.assign(layer="participant"))
    data = pd.concat(frames, ignore_index=True)
    return data[["layer", *[c for c in data.columns if c != "layer"]]]


# --- bars and marks ---------------------------------------------------------------------

class Marks:
    """Collects bar ends (and the participants' points on them) on one axis, then places marks and
    brackets beyond them."""

    def __init__(self, ax):
        self.ax = ax
        self.ends: dict[float, float] = {}
        self.extent = [0.0, 0.0]

    def bars(self, xs, values, errors, width: float, color: str, label: str) -> list[float]:
        """Bars with error bars; nothing (and no legend entry) when ``xs`` is empty."""
        values = [_finite(v) for v in values]
        errors = [_finite(e) for e in errors]
        if not values:
            return []
        self.ax.bar(xs, values, width, yerr=errors, color=color, label=label, capsize=2, error_kw={"lw": 0.8})
        ends = []
        for x, v, e in zip(xs, values, errors, strict=True):
            end = v + e if v >= 0 else v - e
            self.ends[round(x, 6)] = end
            self._grow(end)
            ends.append(end)
        return ends

    def points(self, xs, values) -> None:
        """Values drawn at bars ``xs``: marks above a bar clear its highest point too."""
        for x, v in zip(xs, values, strict=True):
            if not math.isfinite(v):
                continue
            key = round(float(x), 6)
            end = self.ends.get(key, 0.0)
            self.ends[key] = max(end, v) if end >= 0 else min(end, v)
            self._grow(v)

    def _pad(self) -> float:
        return 0.06 * max(self.extent[1] - self.extent[0], 1e-12)

    def at_bar(self, x: float, p_bh: float, color: str) -> None:
        mark = significance_mark(p_bh)
        end = self.ends.get(round(x, 6))
        if not mark or end is None:
            return
        y = end + (0.2 * self._pad() if end >= 0 else -0.2 * self._pad())
        self.ax.annotate(mark, (x, y), ha="center", va="bottom" if end >= 0 else "top", color=color, fontsize=8)
        self._grow(y + (self._pad() if end >= 0 else -self._pad()))

    def bracket(self, x0: float, x1: float, p_bh: float, color: str = "black") -> None:
        mark = significance_mark(p_bh)
        ends = [e for x, e in self.ends.items() if min(x0, x1) - 1e-5 <= x <= max(x0, x1) + 1e-5]
        if not mark or not ends:
            return
        down = abs(min(ends)) > abs(max(ends))
        y = (min(ends) - 2.2 * self._pad()) if down else (max(ends) + 2.2 * self._pad())
        self.ax.plot([x0, x1], [y, y], color=color, lw=0.8)
        self.ax.annotate(mark, ((x0 + x1) / 2, y), ha="center", va="top" if down else "bottom", color=color,
                         fontsize=9)
        self._grow(y - 1.5 * self._pad() if down else y + 1.5 * self._pad())

    def _grow(self, y: float) -> None:
        self.extent = [min(self.extent[0], y), max(self.extent[1], y)]

    def finish(self) -> None:
        low, high = self.extent
        if not high > low:
            return
        pad = 0.02 * (high - low)
        self.ax.set_ylim(low - pad if low < 0 else 0.0, high + pad if high > 0 else 0.0)


def legend_below(fig, ax) -> None:
    """The axis's legend entries (only what was drawn) in one row under the figure."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(handles), frameon=False, fontsize="small")
