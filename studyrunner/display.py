"""The participant's marker-following guide (Section III-A: GUI at 30 Hz, Fig. 3b).

A horizontal scale of wrist angle (flexion to the right) with the target
marker, the current-angle cursor and, for reaching, the tolerance band. It
runs in its own process and reads the latest values from shared memory, so
the 100 Hz loop never waits for drawing (latest value wins, frames may be
skipped). ``draw_frame`` is the drawing itself; tests call it on an Agg
figure.
"""
from __future__ import annotations

__all__ = ["GuideFrame", "draw_frame", "new_guide_figure", "GuideDisplay", "NullDisplay", "open_display"]

import math
import multiprocessing as mp
import os
import time
from dataclasses import dataclass

RANGE_DEG = 45.0


@dataclass
class GuideFrame:
    """Artists of one guide figure, updated in place each frame."""

    figure: object
    axes: object
    target: object
    cursor: object
    band: object
    title: object


def new_guide_figure(figure=None) -> GuideFrame:
    """Create the guide's artists on ``figure`` (a new matplotlib Figure if None)."""
    from matplotlib.patches import Rectangle

    if figure is None:
        from matplotlib.figure import Figure

        figure = Figure(figsize=(8, 2.5))
    ax = figure.add_subplot(1, 1, 1)
    ax.set_xlim(-RANGE_DEG, RANGE_DEG)
    ax.set_ylim(-1, 1)
    ax.set_yticks([])
    ax.set_xlabel("wrist angle (deg)   extension <  > flexion")
    ax.axvline(0.0, color="0.8", lw=1)
    band = Rectangle((0.0, 0.0), 0.0, 1.0, transform=ax.get_xaxis_transform(), color="tab:green",
                     alpha=0.2, visible=False)
    ax.add_patch(band)
    (target,) = ax.plot([math.nan], [0.0], "o", ms=18, color="tab:red", label="target")
    (cursor,) = ax.plot([math.nan, math.nan], [-0.8, 0.8], "-", lw=4, color="tab:blue", label="you")
    title = ax.set_title("")
    return GuideFrame(figure, ax, target, cursor, band, title)


def draw_frame(frame: GuideFrame, target_deg: float, theta_deg: float,
               tolerance_deg: float = math.nan, text: str = "") -> None:
    """Place target, cursor and tolerance band at the given angles (data coordinates = degrees)."""
    frame.target.set_data([target_deg], [0.0])
    frame.cursor.set_data([theta_deg, theta_deg], [-0.8, 0.8])
    if math.isfinite(tolerance_deg) and math.isfinite(target_deg):
        frame.band.set_x(target_deg - tolerance_deg)
        frame.band.set_width(2.0 * tolerance_deg)
        frame.band.set_visible(True)
    else:
        frame.band.set_visible(False)
    frame.title.set_text(text)


def _display_main(shared, rate_hz: float) -> None:  # pragma: no cover - runs in the child process
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the runner's: it closes the guide
    try:
        import matplotlib.pyplot as plt

        fig = plt.figure("Exosuit guide", figsize=(8, 2.5))
        frame = new_guide_figure(fig)
        plt.show(block=False)
    except Exception:  # no usable GUI backend: the guide is optional
        return
    period = 1.0 / rate_hz
    while shared[4] >= 0:
        draw_frame(frame, shared[0], shared[1], shared[2])
        fig.canvas.draw_idle()
        fig.canvas.flush_events()
        time.sleep(period)
    plt.close(fig)


class NullDisplay:
    """Used with ``--no-display`` and on headless machines."""

    reason = "display disabled"

    def show(self, target_deg: float, theta_deg: float, tolerance_deg: float = math.nan) -> None:
        pass

    def close(self) -> None:
        pass


class GuideDisplay:
    """The guide in its own process, fed latest-value-wins through shared memory."""

    def __init__(self, rate_hz: float):
        ctx = mp.get_context("spawn")
        self._shared = ctx.Array("d", [math.nan, math.nan, math.nan, 0.0, 0.0], lock=False)
        self._process = ctx.Process(target=_display_main, args=(self._shared, rate_hz), daemon=True)
        self._process.start()

    def show(self, target_deg: float, theta_deg: float, tolerance_deg: float = math.nan) -> None:
        shared = self._shared
        shared[0] = target_deg
        shared[1] = theta_deg
        shared[2] = tolerance_deg
        shared[4] += 1.0

    def close(self) -> None:
        self._shared[4] = -1.0
        self._process.join(timeout=2.0)
        if self._process.is_alive():
            self._process.terminate()


def open_display(enabled: bool, rate_hz: float) -> GuideDisplay | NullDisplay:
    """The guide if asked for and a screen exists, else a ``NullDisplay`` saying why."""
    if not enabled:
        return NullDisplay()
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        null = NullDisplay()
        null.reason = "no screen (DISPLAY is not set): running without the participant guide"
        return null
    return GuideDisplay(rate_hz)
