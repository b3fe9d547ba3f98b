"""The participant's screen (Section III-A: marker-following GUI at 30 Hz, Fig. 3b).

Two contracts:

- :class:`DisplaySettings`, the protocol's ``display`` section: which screen the guide
  fills (a monitor index, or ``windowed``), its colours and marker sizes, the countdown
  before tracking and reaching trials, and every text the participant reads
  (:class:`DisplayTexts`, with English defaults, so a lab can translate them).
- :class:`DisplayTiming`, ``trial.json``'s ``display``: the frame rate the guide's process
  achieved during the trial and the age of the drawn sample (from the loop handing the
  sample over to the frame showing it), p50 and p99.

The refresh rate itself stays ``rig.display_rate_hz``.
"""
from __future__ import annotations

__all__ = ["Color", "DisplayTexts", "DisplaySettings", "DisplayTiming", "TIME_LEFT_FIELD", "COUNTDOWN_KINDS"]

import string
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

COUNTDOWN_KINDS = ("assisted_tracking", "target_reaching")
"""The block kinds whose trials start after ``DisplaySettings.countdown_s`` (when a guide is shown)."""

Color = Annotated[str, Field(pattern=r"^#[0-9A-Fa-f]{6}$")]
"""A colour as ``#RRGGBB``."""
Text = Annotated[str, Field(max_length=600)]
TIME_LEFT_FIELD = "seconds"
"""The one placeholder of ``texts.time_left``: ``{seconds}``, the whole seconds left."""


class _Strict(BaseModel):
    """Unknown keys are errors, values validated on assignment (as ``protocol.StrictModel``)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, use_attribute_docstrings=True)


class DisplayTexts(_Strict):
    """What the participant reads on the guide; translate any of them in the protocol."""

    relax: Text = "Relax your hand and arm. The exosuit moves your wrist."
    """Shown during the pressure range, the calibration and the feedforward (study 1) trials."""
    track: Text = "Follow the red target with the blue cursor."
    """Shown above the scale during an assisted tracking trial."""
    reach: Text = "Move the blue cursor into the green band and hold it there."
    """Shown above the scale during a target reaching trial."""
    get_ready: Text = "Get ready"
    """Above the countdown before each tracking or reaching trial."""
    mvc_flexion: Text = "Flex your wrist as hard as you can!"
    """The MVC prompt of a flexion contraction, shown with the time left."""
    mvc_extension: Text = "Extend your wrist as hard as you can!"
    """The MVC prompt of an extension contraction, shown with the time left."""
    rest: Text = "Rest"
    """Rest blocks and the pauses between trials, shown with the time left."""
    time_left: Text = "{seconds} s"
    """How the time left is written; ``{seconds}`` is replaced by the whole seconds left."""
    flexion: Text = "flexion"
    """The word at the flexion end (right) of the angle scale."""
    extension: Text = "extension"
    """The word at the extension end (left) of the angle scale."""
    hold: Text = "hold"
    """Beside the dwell indicator under the reaching band (time inside, of the dwell needed)."""

    @field_validator("time_left")
    @classmethod
    def _one_placeholder(cls, value: str) -> str:
        try:
            names = [name for _, name, _, _ in string.Formatter().parse(value) if name is not None]
        except ValueError as error:
            raise ValueError(f"not a valid text with a {{{TIME_LEFT_FIELD}}} placeholder: {error}") from None
        if names != [TIME_LEFT_FIELD]:
            raise ValueError(f"must contain {{{TIME_LEFT_FIELD}}} once and no other {{...}} field, got {value!r}")
        return value


class DisplaySettings(_Strict):
    """The participant's guide: where it is shown, how it looks, what it says."""

    screen: Annotated[int, Field(ge=0, le=15)] | Literal["windowed"] = 0
    """The monitor the guide fills (0: the first, as ``xrandr --listmonitors`` numbers them), or
    ``windowed``: a plain window of ``window_width_px`` x ``window_height_px`` to move where wanted."""
    window_width_px: Annotated[int, Field(ge=320, le=8192)] = 1280
    """Width of the ``windowed`` guide, pixels."""
    window_height_px: Annotated[int, Field(ge=200, le=8192)] = 800
    """Height of the ``windowed`` guide, pixels."""
    range_deg: Annotated[float, Field(ge=10, le=90, allow_inf_nan=False)] = 45.0
    """The scale runs from ``-range_deg`` (extension, left) to ``+range_deg`` (flexion, right), deg."""
    background_color: Color = "#000000"
    """Background of the whole screen."""
    text_color: Color = "#FFFFFF"
    """Instructions, countdowns and the scale's words."""
    scale_color: Color = "#A0A0A0"
    """The angle scale, its ticks and numbers."""
    target_color: Color = "#FF3B30"
    """The target marker."""
    cursor_color: Color = "#00C8FF"
    """The cursor (the participant's wrist angle)."""
    band_color: Color = "#1E7B34"
    """The reaching tolerance band around the target."""
    dwell_color: Color = "#7CFF7C"
    """The dwell indicator filling the band's width while the cursor stays inside."""
    target_size_px: Annotated[int, Field(ge=8, le=400)] = 64
    """Diameter of the target marker, pixels."""
    cursor_width_px: Annotated[int, Field(ge=2, le=100)] = 14
    """Width of the cursor bar, pixels (its height is the target's twice)."""
    text_size_px: Annotated[int, Field(ge=10, le=300)] = 48
    """Height of the instruction text, pixels (countdowns are drawn three times as large)."""
    countdown_s: Annotated[float, Field(ge=0, le=30, allow_inf_nan=False)] = 3.0
    """Countdown before each tracking and reaching trial, s (0: none). It runs before the trial's
    first tick, rig vented and nothing recorded, only when the guide is shown."""
    texts: DisplayTexts = Field(default_factory=DisplayTexts)
    """Every text the participant reads."""


class DisplayTiming(_Strict):
    """``trial.json`` ``display``: how the guide kept up during the trial (issue 18)."""

    mode: Literal["fullscreen", "windowed", "offscreen"]
    """Where the frames went: a full-screen window, a plain window, or an off-screen buffer (Agg)."""
    target_rate_hz: float
    """The rate asked for (``rig.display_rate_hz``)."""
    frames: int
    """Frames drawn during the trial."""
    rate_hz: float | None = None
    """Achieved frame rate, (frames - 1) / (last frame - first frame); None below two frames."""
    frame_interval_p99_s: float | None = None
    """99th percentile of the time between frames, s."""
    sample_age_p50_s: float | None = None
    """Median time from the loop handing a sample over to the frame showing it being drawn, s."""
    sample_age_p99_s: float | None = None
    """99th percentile of that age, s."""
    sample_age_max_s: float | None = None
    """Largest age, s."""
