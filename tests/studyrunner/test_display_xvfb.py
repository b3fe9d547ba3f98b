"""The participant's guide on a real (virtual) X screen (issue 18): a dry run of a shortened
``protocols/demo.yaml`` with the guide on Xvfb, screenshots during the instruction, the
calibration, an MVC, a tracking trial, a reaching trial and a rest, and the countdown and
between-trial rest screens of the guide itself.

Each screenshot is compared with the frame the same drawing code renders off-screen (Agg)
for the state the runner had handed over at that moment (read from the shared memory):
the guide covers the whole screen, its text is on screen, and target, cursor and band sit
at the columns the recorded angles in ``kin.tsv`` map to. Needs Xvfb (``apt-get install
xvfb``) and Pillow's X11 screen grab.
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from data_schema.display_settings import DisplaySettings
from data_schema.layout import KIN_FILE, MANIFEST_FILE, SIDECAR_FILE, TRIALS_DIR
from data_schema.rig import ParticipantTask
from data_schema.session import SessionManifest, TrialSidecar
from studyrunner import session as session_module
from studyrunner.display import GuideDisplay, SharedGuide
from studyrunner.guide_screen import GuideRenderer, GuideState, Screen, render_offscreen
from studyrunner.observer import RunObserver
from studyrunner.session import RunOptions, start_session

pytestmark = [pytest.mark.slow, pytest.mark.skipif(shutil.which("Xvfb") is None,
                                                   reason="Xvfb is not installed (apt-get install xvfb)")]

ROOT = Path(__file__).resolve().parents[2]
W, H = 1280, 800
BACKGROUND = "#102030"
"""Not the X root window's black: every pixel of the screen being it or a drawn thing shows the guide covers it."""
SETTINGS = DisplaySettings(background_color=BACKGROUND)
SETTLE_S = 0.3
"""How long a screenshot waits for the guide to draw the frozen state (about nine frames at 30 Hz)."""


@pytest.fixture
def xvfb(monkeypatch):
    """A 1280 x 800 virtual X screen on a free display number, as ``DISPLAY``."""
    number = next(n for n in range(91, 200) if not Path(f"/tmp/.X{n}-lock").exists()
                  and not Path(f"/tmp/.X11-unix/X{n}").exists())
    server = subprocess.Popen(["Xvfb", f":{number}", "-screen", "0", f"{W}x{H}x24", "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 10.0
        while not Path(f"/tmp/.X11-unix/X{number}").exists():
            if server.poll() is not None or time.monotonic() > deadline:
                pytest.skip(f"Xvfb :{number} did not start")
            time.sleep(0.05)
        monkeypatch.setenv("DISPLAY", f":{number}")
        monkeypatch.delenv("MPLBACKEND", raising=False)
        yield f":{number}"
    finally:
        server.terminate()
        server.wait(timeout=10)


def grab(display: str) -> np.ndarray:
    from PIL import ImageGrab

    return np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB"))


def _state_now(shared: SharedGuide) -> GuideState:
    state, _ = shared.read_state(time.monotonic())
    return state


def _mismatch(shot: np.ndarray, reference: np.ndarray) -> float:
    """Fraction of pixels that differ by more than a rounding step in any channel."""
    return float((np.abs(shot.astype(int) - reference.astype(int)).max(axis=2) > 2).mean())


def _drawn_shot(display: str, expected: np.ndarray, timeout_s: float = 10.0) -> np.ndarray:
    """A screenshot of a guide showing a frozen state, once its top-left ``expected.shape`` matches
    ``expected`` (the guide draws at 30 Hz, but on a loaded machine its first frames after a change
    can come later than :data:`SETTLE_S`); the last shot when none does within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    h, w = expected.shape[:2]
    while True:
        shot = grab(display)
        if _mismatch(shot[:h, :w], expected) < 0.001 or time.monotonic() > deadline:
            return shot
        time.sleep(0.1)


def _columns(rgb: np.ndarray, colour: str, tol: int = 30) -> np.ndarray:
    wanted = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
    return np.where((np.abs(rgb.astype(int) - wanted).sum(axis=2) < tol).any(axis=0))[0]


class Screenshots(RunObserver):
    """Takes one screenshot in the first trial of each kind it waits for, once ``t_s`` has passed.

    The loop is on virtual time and waits inside ``live`` (called after the tick handed its
    sample to the guide), so the guide keeps drawing exactly that state while the shot is taken.
    """

    def __init__(self, display: str, wanted: dict[str, float]):
        self.display, self.wanted = display, dict(wanted)
        self.guide: GuideDisplay | None = None
        self.shots: dict[str, tuple[int, float, GuideState, np.ndarray]] = {}

    def live(self, status):
        at = self.wanted.get(status.kind)
        if at is None or status.kind in self.shots or status.t_s < at or self.guide is None:
            return
        time.sleep(SETTLE_S)
        state = _state_now(self.guide.shared)
        shot = grab(self.display)
        state.clock_left_s = _state_now(self.guide.shared).clock_left_s  # the clock as it was at the shot
        self.shots[status.kind] = (status.trial_index, status.t_s, state, shot)


def _short_demo(tmp_path: Path) -> Path:
    """protocols/demo.yaml without the feedforward block, one condition per trial block, the test's colours."""
    data = yaml.safe_load((ROOT / "protocols" / "demo.yaml").read_text())
    blocks = {b["id"]: b for b in data["blocks"]}
    blocks["mvc"].update(directions=["flexion"], duration_s=2)
    blocks["tracking"].update(conditions=["none"], speeds=[{"speed_dps": 40, "duration_s": 6}],
                              condition_order={"mode": "fixed"})
    blocks["reaching"].update(conditions=["none"], repeats=1)
    data["blocks"] = [blocks[k] for k in ("welcome", "settle", "range", "calib", "mvc", "tracking", "reaching")]
    data["display"] = {"background_color": BACKGROUND, "countdown_s": 1}
    path = tmp_path / "demo_short.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _recorded(session: Path, trial_index: int, t_s: float) -> pd.Series:
    manifest = SessionManifest.model_validate_json((session / MANIFEST_FILE).read_text())
    folder = next(r.folder for r in manifest.trials if r.index == trial_index)
    kin = pd.read_csv(session / folder / KIN_FILE, sep="\t")
    return kin.iloc[int(np.argmin(np.abs(kin["t"].to_numpy() - t_s)))]


def _run_with_screenshots(tmp_path, monkeypatch, display):
    wanted = {"instruction": 0.0, "rest": 0.0, "calibration": 5.0, "mvc": 0.5,
              "assisted_tracking": 2.0, "target_reaching": 0.3}
    observer = Screenshots(display, wanted)
    opened = session_module.open_display

    def keep(*args, **kwargs):
        observer.guide = opened(*args, **kwargs)
        return observer.guide

    monkeypatch.setattr(session_module, "open_display", keep)
    outcome = start_session(_short_demo(tmp_path), "X01", RunOptions(data_dir=tmp_path / "data", dry_run=True,
                                                                    observer=observer))
    return outcome, observer


def test_guide_on_a_virtual_screen_during_a_dry_run(tmp_path, monkeypatch, xvfb):
    outcome, observer = _run_with_screenshots(tmp_path, monkeypatch, xvfb)
    assert outcome.status == "complete", outcome.reason
    assert isinstance(observer.guide, GuideDisplay)
    assert sorted(observer.shots) == sorted(["instruction", "rest", "calibration", "mvc", "assisted_tracking",
                                             "target_reaching"])
    renderer = _agg_renderer()
    for kind, (index, t_s, state, shot) in observer.shots.items():
        assert shot.shape == (H, W, 3), kind                                   # the whole screen was grabbed
        reference = render_offscreen(state, SETTINGS, W, H)
        assert _mismatch(shot, reference) < 0.001, kind                        # what the drawing code renders
        assert (shot[[0, -1]] == reference[[0, -1]]).all(), kind              # edge to edge: full screen
        assert state.screen.heading, kind
        blank = render_offscreen(GuideState(Screen(state.screen.layout, "", "none"), state.target_deg,
                                            state.theta_deg, state.tolerance_deg, state.dwell_fraction),
                                 SETTINGS, W, H)
        assert _mismatch(shot, blank) > 0.002, kind                            # its text is on screen
        if state.screen.layout == "guide":
            _markers_where_recorded(kind, shot, renderer, _recorded(outcome.path, index, t_s), state)
    _every_trial_has_display_timing(outcome.path)


def _agg_renderer() -> GuideRenderer:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(W / 100, H / 100), dpi=100)
    FigureCanvasAgg(figure)
    return GuideRenderer(figure, SETTINGS)


def _markers_where_recorded(kind, shot, renderer, row, state) -> None:
    """The cursor at the recorded angle, the target at the recorded target, the band around it."""
    assert state.theta_deg == pytest.approx(row["theta_deg"], abs=1e-3), kind   # the tick's (kin.tsv: 4 decimals)
    cursor = _columns(shot, SETTINGS.cursor_color)
    assert abs(cursor.mean() - renderer.angle_x_px(row["theta_deg"])) < 2, kind
    if math.isnan(row["target_deg"]):
        assert _columns(shot, SETTINGS.target_color).size == 0, kind
        return
    assert state.target_deg == pytest.approx(row["target_deg"], abs=1e-3), kind
    x_px, radius_px = renderer.angle_x_px(row["target_deg"]), 0.5 * SETTINGS.target_size_px
    _span(kind, _columns(shot, SETTINGS.target_color), x_px - radius_px, x_px + radius_px, cursor)
    if kind == "target_reaching":
        lo_px = renderer.angle_x_px(row["target_deg"] - state.tolerance_deg)
        hi_px = renderer.angle_x_px(row["target_deg"] + state.tolerance_deg)
        _span(kind, _columns(shot, SETTINGS.band_color), lo_px, hi_px, cursor)


def _span(kind, columns, lo_px, hi_px, cursor) -> None:
    """``columns`` run from ``lo_px`` to ``hi_px``; where the cursor (drawn on top) covers an end, within them."""
    assert columns.size, kind
    assert columns.min() >= lo_px - 2 and columns.max() <= hi_px + 2, kind
    if not ((cursor >= lo_px - 2) & (cursor <= hi_px + 2)).any():
        assert columns.min() == pytest.approx(lo_px, abs=2), kind
        assert columns.max() == pytest.approx(hi_px, abs=2), kind


def _every_trial_has_display_timing(session: Path) -> None:
    paths = sorted(session.glob(f"{TRIALS_DIR}/*/{SIDECAR_FILE}"))
    sidecars = [TrialSidecar.model_validate_json(p.read_text()) for p in paths]
    assert sidecars
    for sidecar in sidecars:
        timing = sidecar.display
        assert timing is not None and timing.mode == "fullscreen"
        assert timing.target_rate_hz == 30.0
    paused = [s.display for s in sidecars if s.display.frames >= 5]            # the trials a screenshot held
    assert len(paused) >= 6
    for timing in paused:
        assert timing.rate_hz > 10.0
        assert timing.sample_age_p50_s is not None and timing.sample_age_p99_s >= timing.sample_age_p50_s


def test_countdown_mvc_rest_and_instruction_screens_of_the_guide(xvfb):
    guide = GuideDisplay(30.0, SETTINGS)
    try:
        assert guide.alive
        cases = [lambda: guide.countdown("assisted_tracking"),
                 lambda: guide.begin_trial("mvc", ParticipantTask.MVC_EXTENSION, {}, 5.0),
                 lambda: guide.rest(10.0),
                 lambda: guide.message("Bitte warten Sie, bis es weitergeht.")]
        for show in cases:
            show()
            time.sleep(SETTLE_S)
            state = _state_now(guide.shared)
            shot = grab(xvfb)
            state.clock_left_s = _state_now(guide.shared).clock_left_s
            assert _mismatch(shot, render_offscreen(state, SETTINGS, W, H)) < 0.001, state.screen
        assert guide.end_trial() is not None
        assert guide.countdown("calibration") == 0.0                          # only tracking and reaching
    finally:
        guide.close()
    assert not guide.alive


def test_the_guide_ignores_the_keyboard_and_a_close_request(xvfb):
    """xdotool, where installed, types and clicks at the guide; it stays up and unchanged."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed")
    guide = GuideDisplay(30.0, SETTINGS)
    try:
        guide.begin_trial("assisted_tracking", ParticipantTask.TRACK, {}, 5.0)
        guide.show(10.0, -5.0)
        env = {**os.environ, "DISPLAY": xvfb}
        for args in (["mousemove", "640", "400", "click", "1"], ["key", "ctrl+w", "q", "Escape", "alt+F4"]):
            subprocess.run(["xdotool", *args], env=env, check=False, timeout=10)
        time.sleep(SETTLE_S)
        expected = render_offscreen(_state_now(guide.shared), SETTINGS, W, H)
        shot = _drawn_shot(xvfb, expected)
        assert guide.alive
        assert _mismatch(shot, expected) < 0.001
    finally:
        guide.close()


def test_windowed_guide_is_a_plain_window_of_the_set_size(xvfb):
    settings = DisplaySettings(screen="windowed", window_width_px=800, window_height_px=600,
                               background_color=BACKGROUND)
    guide = GuideDisplay(30.0, settings)
    try:
        guide.begin_trial("assisted_tracking", ParticipantTask.TRACK, {}, 5.0)
        guide.show(-12.0, 3.0)
        state = _state_now(guide.shared)
        expected = render_offscreen(state, settings, 800, 600)
        shot = _drawn_shot(xvfb, expected)
        timing = guide.end_trial()
    finally:
        guide.close()
    assert timing.mode == "windowed"
    assert _mismatch(shot[:600, :800], expected) < 0.001  # no WM: at 0, 0
    assert (shot[600:] != np.array([0x10, 0x20, 0x30])).any(axis=2).all()    # nothing of it below its size
