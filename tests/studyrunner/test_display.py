"""The guide renders off-screen (Agg): target and cursor are drawn where the angles say."""
import math

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from studyrunner.display import NullDisplay, draw_frame, new_guide_figure, open_display  # noqa: E402


def _render(target, theta, tol=math.nan):
    fig = Figure(figsize=(8, 2.5), dpi=100)
    FigureCanvasAgg(fig)
    frame = new_guide_figure(fig)
    draw_frame(frame, target, theta, tol)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return frame, rgba


def _columns_with(rgba, rgb, tol=40):
    diff = np.abs(rgba[..., :3].astype(int) - np.array(rgb)[None, None, :]).sum(axis=2)
    return np.where((diff < tol).any(axis=0))[0]


def _x_pixel(frame, angle, height):
    x, _ = frame.axes.transData.transform((angle, 0.0))
    return x


RED = (214, 39, 40)      # tab:red (target)
BLUE = (31, 119, 180)    # tab:blue (cursor)


@pytest.mark.parametrize("target,theta", [(15.0, -10.0), (-30.0, 5.0), (0.0, 20.0)])
def test_tracking_frame_positions(target, theta):
    frame, rgba = _render(target, theta)
    h = rgba.shape[0]
    red_cols = _columns_with(rgba, RED)
    blue_cols = _columns_with(rgba, BLUE)
    assert red_cols.size and blue_cols.size
    assert abs(red_cols.mean() - _x_pixel(frame, target, h)) < 3
    assert abs(blue_cols.mean() - _x_pixel(frame, theta, h)) < 3


def test_reaching_frame_shows_tolerance_band():
    frame, rgba = _render(10.0, -5.0, tol=2.5)
    assert frame.band.get_visible()
    assert frame.band.get_x() == pytest.approx(7.5)
    assert frame.band.get_x() + frame.band.get_width() == pytest.approx(12.5)
    green = _columns_with(rgba, (212, 236, 212), tol=12)   # tab:green at alpha 0.2 on white
    lo, hi = _x_pixel(frame, 7.5, 0), _x_pixel(frame, 12.5, 0)
    assert green.size and lo - 2 <= green.min() and green.max() <= hi + 2
    frame2, _ = _render(10.0, -5.0)
    assert not frame2.band.get_visible()


def test_headless_or_disabled_display_is_null(monkeypatch):
    assert isinstance(open_display(False, 30), NullDisplay)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    null = open_display(True, 30)
    assert isinstance(null, NullDisplay) and "DISPLAY" in null.reason
