"""The participant's guide in its own process (Section III-A: GUI at 30 Hz, Fig. 3b).

The runner's side (:class:`GuideDisplay`) and the guide's process (``python -m
studyrunner.guide_process``) share one small memory map (:class:`SharedGuide`): the loop's
latest sample (target, angle, tolerance, dwell fraction and the monotonic time it was
handed over; :meth:`GuideDisplay.show` is five float stores), the screen (a
:class:`~studyrunner.guide_screen.Screen` as UTF-8 JSON behind a sequence number) with
its clock's end, and a result area through which the guide hands back each trial's
frame timing (:class:`~data_schema.display_settings.DisplayTiming`, into ``trial.json``).
Latest value wins: the loop never waits for drawing, frames may skip samples.

The guide fills the monitor the protocol names (``display.screen``), without decorations,
toolbar or mouse pointer, and ignores mouse and keyboard; ``windowed`` gives a plain
window. With ``MPLBACKEND=Agg`` it draws the same frames off-screen (no screen needed).
It never harms the session: a guide that cannot start, dies or is closed is reported by
:meth:`GuideDisplay.problem` (the runner logs ``display_lost`` and tells the operator)
and the session goes on without it. It dies with the runner, SIGKILL included
(``PR_SET_PDEATHSIG``, and it polls its parent).
"""
from __future__ import annotations

__all__ = ["SharedGuide", "GuideDisplay", "NullDisplay", "open_display", "COUNTDOWN_KINDS"]

import math
import mmap
import os
import subprocess
import sys
import tempfile
import time
from array import array
from dataclasses import replace

from data_schema.display_settings import COUNTDOWN_KINDS, DisplaySettings, DisplayTiming
from data_schema.rig import ParticipantTask

from .guide_screen import GuideState, Screen, countdown_screen, rest_screen, trial_screen

_READY_WAIT_S = 15.0
"""How long opening the guide waits for its first frame (its start-up imports matplotlib and Tk)."""
_RESULT_WAIT_S = 0.5
"""How long the end of a trial waits (beyond two frames) for the guide's timing of it."""


class SharedGuide:
    """The memory both processes map: doubles at fixed slots, the screen's UTF-8 JSON, the result's JSON."""

    (TARGET, THETA, TOLERANCE, DWELL, SAMPLE_T, STOP, SCREEN_SEQ, SCREEN_LEN, CLOCK_END, TRIAL, TRIAL_T0,
     TRIAL_END, RESULT_SEQ, RESULT_LEN, READY) = range(15)
    N_DOUBLES = 16
    TEXT_BYTES = 16384
    RESULT_BYTES = 4096
    SIZE = N_DOUBLES * 8 + TEXT_BYTES + RESULT_BYTES

    def __init__(self, buffer: mmap.mmap):
        self.map = buffer
        self.d = memoryview(buffer).cast("d")[: self.N_DOUBLES]
        self._seen_seq = -1.0
        self._screen = Screen()

    def reset(self) -> None:
        """Everything NaN but the counters and flags, which start at 0; an empty message screen."""
        self.d[:] = array("d", [math.nan] * self.N_DOUBLES)
        for slot in (self.STOP, self.SCREEN_SEQ, self.TRIAL, self.TRIAL_END, self.RESULT_SEQ, self.RESULT_LEN,
                     self.READY):
            self.d[slot] = 0.0
        self.write_screen(Screen("message", ""), math.nan)

    def write_result(self, trial: float, timing: DisplayTiming) -> None:
        """The guide's side: trial ``trial``'s timing, then its number in ``RESULT_SEQ``."""
        data = timing.model_dump_json().encode("utf-8")[: self.RESULT_BYTES]
        start = self.N_DOUBLES * 8 + self.TEXT_BYTES
        self.map[start: start + len(data)] = data
        self.d[self.RESULT_LEN] = len(data)
        self.d[self.RESULT_SEQ] = trial

    def read_result(self) -> DisplayTiming:
        start = self.N_DOUBLES * 8 + self.TEXT_BYTES
        return DisplayTiming.model_validate_json(bytes(self.map[start: start + int(self.d[self.RESULT_LEN])]))

    def write_screen(self, screen: Screen, clock_end_s: float) -> None:
        """Publish ``screen`` (seqlock: odd while writing) with its clock's end on the monotonic clock."""
        data = screen.to_json().encode("utf-8")
        while len(data) > self.TEXT_BYTES:  # a very long instruction: its end is cut, the JSON stays whole
            screen = replace(screen, heading=screen.heading[: len(screen.heading) * 9 // 10])
            data = screen.to_json().encode("utf-8")
        d = self.d
        d[self.SCREEN_SEQ] += 1.0
        self.map[self.N_DOUBLES * 8: self.N_DOUBLES * 8 + len(data)] = data
        d[self.SCREEN_LEN] = len(data)
        d[self.CLOCK_END] = clock_end_s
        d[self.SCREEN_SEQ] += 1.0

    def read_screen(self) -> Screen:
        """The latest complete screen (the previous one while a new one is being written)."""
        d = self.d
        seq = d[self.SCREEN_SEQ]
        if seq != self._seen_seq and seq % 2 == 0:
            start = self.N_DOUBLES * 8
            raw = bytes(self.map[start: start + int(d[self.SCREEN_LEN])])
            if d[self.SCREEN_SEQ] == seq:
                self._screen, self._seen_seq = Screen.from_json(raw.decode("utf-8")), seq
        return self._screen

    def read_state(self, now_s: float) -> tuple[GuideState, float]:
        """The frame to draw now and the hand-over time of its sample."""
        d = self.d
        sample_t = d[self.SAMPLE_T]
        state = GuideState(self.read_screen(), d[self.TARGET], d[self.THETA], d[self.TOLERANCE], d[self.DWELL],
                           d[self.CLOCK_END] - now_s)
        return state, sample_t


class NullDisplay:
    """Used with ``--no-display`` and where no screen exists: nothing is shown, nothing waits."""

    reason: str | None = None
    """Why there is no guide although one was asked for (no screen); None when it was switched off."""

    def show(self, target_deg: float, theta_deg: float, tolerance_deg: float = math.nan,
             dwell_fraction: float = math.nan) -> None:
        """Nothing to draw on."""

    def countdown(self, kind: str) -> float:
        """No countdown without a guide: the trial starts at once."""
        return 0.0

    def begin_trial(self, kind: str, task: ParticipantTask, details: dict, duration_s: float) -> None:
        """No screen to set up."""

    def end_trial(self) -> DisplayTiming | None:
        return None

    def rest(self, seconds: float) -> None:
        """No rest screen."""

    def message(self, text: str) -> None:
        """No text screen."""

    def problem(self) -> str | None:
        return None

    def close(self) -> None:
        """Nothing to close."""


class GuideDisplay(NullDisplay):
    """The guide in its own process (a plain ``python -m studyrunner.guide_process``, no multiprocessing).

    ``show`` is called by every tick and only stores floats. The other methods run between
    ticks (trial start and end, pauses); once the guide has stopped they do nothing but
    ``problem`` says so once.
    """

    def __init__(self, rate_hz: float, settings: DisplaySettings | None = None):
        self.rate_hz = float(rate_hz)
        self.settings = settings or DisplaySettings()
        self._trial = 0
        self._reported = False
        self._stderr = tempfile.TemporaryFile()
        with tempfile.TemporaryFile() as backing:  # unlinked at once: nothing is left on disk
            backing.truncate(SharedGuide.SIZE)
            self.shared = SharedGuide(mmap.mmap(backing.fileno(), SharedGuide.SIZE))
            self.shared.reset()
            self._process = subprocess.Popen(
                [sys.executable, "-m", "studyrunner.guide_process", str(backing.fileno()), str(os.getpid()),
                 repr(self.rate_hz), self.settings.model_dump_json()],
                pass_fds=(backing.fileno(),), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=self._stderr, close_fds=True,
            )
        self._d = self.shared.d
        try:
            self._wait_ready()
        except BaseException:  # Ctrl-C while the guide starts: it does not outlive the attempt
            self.close()
            raise

    def _wait_ready(self) -> None:
        """Until the guide has drawn its first frame, or stopped, or ``_READY_WAIT_S`` passed."""
        deadline = time.monotonic() + _READY_WAIT_S
        while self._d[SharedGuide.READY] != 1.0 and self.alive and time.monotonic() < deadline:
            time.sleep(0.01)

    @property
    def pid(self) -> int:
        return self._process.pid

    @property
    def alive(self) -> bool:
        return self._process.poll() is None

    def show(self, target_deg: float, theta_deg: float, tolerance_deg: float = math.nan,
             dwell_fraction: float = math.nan) -> None:
        d = self._d
        d[0] = target_deg
        d[1] = theta_deg
        d[2] = tolerance_deg
        d[3] = dwell_fraction
        d[4] = time.monotonic()

    def _screen(self, screen: Screen) -> None:
        now = time.monotonic()
        self.shared.write_screen(screen, now + screen.clock_s if screen.clock != "none" else math.nan)

    def countdown(self, kind: str) -> float:
        """Show the countdown before a ``kind`` trial; its seconds (0: this kind has none, or no guide)."""
        seconds = self.settings.countdown_s
        if kind not in COUNTDOWN_KINDS or not seconds or not self.alive:
            return 0.0
        self.show(math.nan, math.nan)
        self._screen(countdown_screen(seconds, self.settings.texts))
        return seconds

    def begin_trial(self, kind: str, task: ParticipantTask, details: dict, duration_s: float) -> None:
        """Show the trial's screen and start timing its frames."""
        self._screen(trial_screen(kind, task, details, duration_s, self.settings.texts))
        self._trial += 1
        self._d[SharedGuide.TRIAL_T0] = time.monotonic()
        self._d[SharedGuide.TRIAL] = self._trial

    def end_trial(self) -> DisplayTiming | None:
        """Stop timing; the guide's figures for the trial, or None when it has stopped or not answered."""
        d, k = self._d, float(self._trial)
        if not k:
            return None
        d[SharedGuide.TRIAL_END] = k
        deadline = time.monotonic() + _RESULT_WAIT_S + 2.0 / self.rate_hz
        while d[SharedGuide.RESULT_SEQ] != k:
            if not self.alive or time.monotonic() > deadline:
                return None
            time.sleep(0.002)
        return self.shared.read_result()

    def rest(self, seconds: float) -> None:
        """The rest screen with the time left, for a pause between trials."""
        if seconds > 0 and self.alive:
            self.show(math.nan, math.nan)
            self._screen(rest_screen(seconds, self.settings.texts))

    def message(self, text: str) -> None:
        """A text alone on screen until the next trial (an instruction while the operator confirms)."""
        if self.alive:
            self.show(math.nan, math.nan)
            self._screen(Screen("message", text))

    def problem(self) -> str | None:
        """Once, after the guide stopped by itself: what happened (its last error line, its exit status)."""
        code = self._process.poll()
        if code is None or self._reported:
            return None
        self._reported = True
        text = b""
        if not self._stderr.closed:
            self._stderr.seek(0)
            text = self._stderr.read()
        lines = [line for line in text.decode("utf-8", "replace").splitlines() if line.strip()]
        how = f"killed by signal {-code}" if code < 0 else f"exit status {code}"
        said = f": {lines[-1].strip()}" if lines else ""
        return f"the participant's guide stopped ({how}){said}"

    def close(self) -> None:
        """Tell the guide to stop, wait up to 2 s, then kill it; idempotent."""
        self._reported = True  # stopped on purpose: not a problem to report
        if self._process.poll() is None:
            self._d[SharedGuide.STOP] = -1.0
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        if not self._stderr.closed:
            self._stderr.close()


def open_display(enabled: bool, rate_hz: float, settings: DisplaySettings | None = None) -> GuideDisplay | NullDisplay:
    """The guide if asked for and a screen exists, else a ``NullDisplay`` saying why."""
    if not enabled:
        return NullDisplay()
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        null = NullDisplay()
        null.reason = "no screen (DISPLAY is not set): running without the participant guide"
        return null
    return GuideDisplay(rate_hz, settings)
