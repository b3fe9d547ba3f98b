"""Pydantic models of a study protocol (YAML), Sections IV-A and V-A of the paper.

Every quantity carries its unit in its field name; unknown keys are errors.
Loading YAML with line numbers lives in :mod:`data_schema.protocol_io`.

Bounds: everything a session would fail on later is refused here, with the
field's location. Each is a constant of this module, chosen so that a real
study never meets it:

- any duration or pause finite and at most :data:`MAX_DURATION_S` (24 h);
- a participant's plan at most :data:`MAX_PLAN_TRIALS` trials and
  :data:`MAX_PLAN_DURATION_S` (24 h) of planned time, from each block's
  ``plan_size()``; counts whole numbers up to :data:`MAX_COUNT`; a reaching
  trial at most :data:`MAX_TARGETS_PER_TRIAL` targets;
- the loop at 10-1000 Hz, the display at 1-240 Hz, EMG at 100-20 000 Hz; on
  the serial rig the baud rate must move one exchange in half a loop period;
- ``hardware_max_pressure_kpa`` at most :data:`REGULATOR_MAX_KPA` (the regulators' 2 bar);
- calibration: ``chirp_end_hz`` below the loop's Nyquist frequency and at least
  :data:`MIN_CHIRP_END_HZ`, each loop at least :data:`MIN_LOOP_SAMPLES` ticks,
  the chirp at least :data:`MIN_CHIRP_SAMPLES`, the whole at most
  :data:`MAX_CALIBRATION_S`; sinusoids below Nyquist, triangles at least two
  ticks a period; angles within :data:`WRIST_RANGE_DEG`; ``dwell_s`` shorter
  than ``timeout_s``; an MVC 1-120 s.
"""
from __future__ import annotations

__all__ = [
    "StrictModel",
    "OrderSpec",
    "RigCalibration",
    "RigSettings",
    "EMGSettings",
    "ControllerSettings",
    "InstructionBlock",
    "RestBlock",
    "PressureRangeBlock",
    "CalibrationBlock",
    "MVCBlock",
    "FrequencySpec",
    "FeedforwardTrackingBlock",
    "SpeedSpec",
    "AssistedTrackingBlock",
    "TargetReachingBlock",
    "Block",
    "Protocol",
    "BLOCK_KINDS",
    "LocatedValueError",
    "order_value_matches",
    "MAX_DURATION_S",
    "MAX_PLAN_TRIALS",
    "MAX_PLAN_DURATION_S",
    "MAX_COUNT",
    "MAX_TARGETS_PER_TRIAL",
    "MAX_CALIBRATION_S",
    "MIN_LOOP_SAMPLES",
    "MIN_CHIRP_SAMPLES",
    "MIN_CHIRP_END_HZ",
    "REGULATOR_MAX_KPA",
    "PRESSURE_RANGE_VENT_S",
    "WRIST_RANGE_DEG",
    "S3InverseMethod",
    "S3_INVERSE_METHODS",
    "DEFAULT_S3_INVERSE",
]

from collections import Counter
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .channels import MODEL_NAMES, MUSCLES
from .display_settings import DisplaySettings
from .emg_devices import device_options_problem
from .emg_metadata import EMGMetadata
from .lsl import LSLOutletSettings
from .participant_info import ParticipantField

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
MAX_DURATION_S = 86_400.0
"""Any one duration or pause (a rest, a trial, a timeout): finite and at most 24 h."""
MAX_PLAN_TRIALS = 10_000
"""Trials in one participant's plan (the paper's study 2 plans 60)."""
MAX_PLAN_DURATION_S = 86_400.0
"""Planned time of one participant's session, pauses included (24 h; the paper's sessions last ~1 h)."""
MAX_COUNT = 1_000_000_000
"""Any repetition count (``trials_per_condition``, ``repeats``, ...) is a whole number up to a billion,
so the plan's size is computed exactly; the plan's bounds (:data:`MAX_PLAN_TRIALS`,
:data:`MAX_PLAN_DURATION_S`) are what refuse a large count, saying the planned totals."""
MAX_TARGETS_PER_TRIAL = 1_000
"""Targets shown in one reaching trial, ``len(targets_deg) * repeats`` (the paper: 15)."""
MAX_CALIBRATION_S = 3_600.0
"""A calibration recording is kept in memory for identification: at most 1 h (the paper's: 140 s)."""
MIN_LOOP_SAMPLES = 100
"""Loop ticks per calibration loop: identification bins each branch of a loop over the input range
(``controller.calibration_loops`` needs 40 samples a loop; 100 leaves room for 50 per branch)."""
MIN_CHIRP_SAMPLES = 200
"""Loop ticks in the calibration chirp: the output-error fit needs 200 (``controller.lti``)."""
MIN_CHIRP_END_HZ = 2.0
"""The chirp must reach 2 Hz: P(z) is fitted only from input with 1 % of its power above 1 Hz
(``controller.lti``), and a chirp ending at 1 Hz has less."""
REGULATOR_MAX_KPA = 200.0
"""What the rig can do: the Festo VEAB-L-26-D9 regulators are 0-2 bar (the firmware's FW_MAX_DKPA 2000)."""
PRESSURE_RANGE_VENT_S = 1.0
"""Allowance for venting one side after its pressure ramp (pressure_range block)."""
WRIST_RANGE_DEG = 90.0
"""Largest wrist angle a target, amplitude or tolerance may name (the wrist moves about +-80 deg)."""
SERIAL_BYTES_PER_TICK = 45
"""POLL (8 with the host's leading delimiter) and SAMPLE (37) bytes of one serial exchange
(hardware/firmware/PROTOCOL.md "Framing" and "Baud rate")."""
FIRMWARE_WATCHDOG_MS = 100
"""The rig firmware vents when no COMMAND or VENT has arrived for this long (PROTOCOL.md "Safety in the firmware");
a serial rig's loop must tick at least twice in it (:func:`serial_loop_too_slow`)."""


def serial_loop_too_slow(loop_rate_hz: float, watchdog_ms: float = FIRMWARE_WATCHDOG_MS) -> str | None:
    """Why a serial rig cannot run its loop at ``loop_rate_hz``, or None: the firmware vents when no
    command has come for ``watchdog_ms``, so a period over half of it vents between ticks."""
    period_ms = 1e3 / loop_rate_hz
    if period_ms <= watchdog_ms / 2:
        return None
    return (f"the serial rig's firmware vents when no command arrives for {watchdog_ms:g} ms, and a "
            f"{loop_rate_hz:g} Hz loop sends one every {period_ms:.0f} ms: it would vent between ticks; "
            f"use loop_rate_hz >= {2e3 / watchdog_ms:g}")
SERIAL_OPTIONS = ("read_timeout_s", "open_timeout_s", "poll_retry_s")
"""``rig.options`` the serial driver takes (``hardware.rigserial.driver.SerialRig``), seconds in (0, 60]."""

DurationS = Annotated[float, Field(gt=0, le=MAX_DURATION_S, allow_inf_nan=False)]
PauseS = Annotated[float, Field(ge=0, le=MAX_DURATION_S, allow_inf_nan=False)]
Count = Annotated[int, Field(gt=0, le=MAX_COUNT)]
AngleDeg = Annotated[float, Field(gt=0, le=WRIST_RANGE_DEG, allow_inf_nan=False)]
Condition = Literal["none", "static", "dynamic", "dynamic_nolpv"]
ModelName = Literal["S1", "S2", "S3", "D1", "D2", "D3"]
S3InverseMethod = Literal["swap", "exact"]
"""How S3's Preisach map is inverted (Section III-C): ``swap`` the paper's swapped Everett surface
(output -> input, built from the same loops), ``exact`` the numerical inversion of the forward map."""
S3_INVERSE_METHODS: tuple[str, ...] = get_args(S3InverseMethod)
"""The values of :data:`S3InverseMethod`, the paper's first."""
DEFAULT_S3_INVERSE = "exact"
"""The S3 inverse of a protocol that does not say (the shipped study protocols say ``swap``)."""


class LocatedValueError(ValueError):
    """A validator's ``ValueError`` that also says which part of the model is wrong.

    ``loc`` is relative to the model (or field) whose validator raised it, e.g.
    ``("blocks", 3, "id")`` from ``Protocol``; :mod:`data_schema.protocol_io`
    appends it to pydantic's error location to point at the exact YAML node.
    """

    def __init__(self, message: str, loc: tuple[str | int, ...] = ()):
        super().__init__(message)
        self.loc = tuple(loc)


def order_value_matches(name: str, value: float, unit: str) -> bool:
    """Whether an OrderSpec ``first``/``last`` entry names a frequency or speed.

    Frequencies and speeds are named by their number, optionally with the unit:
    ``"0.1"`` or ``"0.1Hz"`` for 0.1 Hz (``unit="Hz"``), ``"8"`` or ``"8dps"``
    for 8 deg/s (``unit="dps"``).
    """
    text = name.strip()
    if text.lower().endswith(unit.lower()):
        text = text[: -len(unit)].strip()
    try:
        return float(text) == float(value)
    except ValueError:
        return False


class StrictModel(BaseModel):
    """Base of every contract: unknown keys are errors, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, use_attribute_docstrings=True)


class OrderSpec(StrictModel):
    """How a list of items (conditions, models, frequencies, speeds) is ordered.

    ``mode``: ``fixed`` keeps the written order; ``shuffled`` draws a
    pseudo-random permutation from the participant's generator;
    ``latin_square`` counterbalances across participants with a balanced Latin
    square row picked by the enrolment number. ``first`` items are placed
    before (in written order) and ``last`` items after the ordered rest.
    ``repetitions``: ``blocked`` runs all repetitions of one item in a row,
    ``interleaved`` runs one round of every item, then the next round.
    """

    mode: Literal["fixed", "shuffled", "latin_square"] = "fixed"
    """fixed: the written order; shuffled: a pseudo-random permutation from the participant's generator; latin_square: a balanced Latin square row chosen by the enrolment number."""
    first: list[str] = Field(default_factory=list)
    """Items placed before the ordered rest, in the written order."""
    last: list[str] = Field(default_factory=list)
    """Items placed after the ordered rest, in the written order."""
    repetitions: Literal["blocked", "interleaved"] = "blocked"
    """blocked: all repetitions of one item in a row; interleaved: one round of every item, then the next round."""

    @model_validator(mode="after")
    def _first_last_disjoint(self) -> OrderSpec:
        for part in ("first", "last"):
            _no_duplicates(getattr(self, part), part)
        both = set(self.first) & set(self.last)
        if both:
            where = next(i for i, x in enumerate(self.last) if x in both)
            raise LocatedValueError(f"items {sorted(both)} are in both 'first' and 'last'", ("last", where))
        return self


_I32 = Annotated[int, Field(ge=-(2**31), le=2**31 - 1)]
_ADC_OFFSET = Annotated[int, Field(ge=0, le=1023)]


class RigCalibration(StrictModel):
    """Raw-count to unit constants of the serial rig (PROTOCOL.md "Unit conversion on the host").

    ``theta_deg = encoder_sign * (counts - encoder_zero_counts) * 360 / 2^14``;
    ``torque_nm = lever_arm_m * (n1 * (lc1 - offset1) - n2 * (lc2 - offset2))`` (> 0 flexion);
    ``p_kpa = adc_kpa_per_count * (adc - adc_offset_counts)`` per side. The defaults are the
    firmware-in-the-loop plant's: AMT22 zero at count 0, load cells 0.1 m from the wrist axis
    at 1 mN per count, regulator feedback 0-200 kPa over the 10-bit ADC.
    """

    encoder_zero_counts: Annotated[int, Field(ge=0, le=16383)] = 0
    """Encoder count (0-16383, 14-bit AMT22) at a wrist angle of 0 deg."""
    encoder_sign: Literal[1, -1] = 1
    """1 or -1: the sign that makes flexion a positive angle."""
    lever_arm_m: PositiveFloat = 0.1
    """Distance from the wrist axis to the load cells, m (torque = force x lever arm)."""
    loadcell_n_per_count_1: PositiveFloat = 0.001
    """Load cell 1 (flexion side) scale, N per count."""
    loadcell_n_per_count_2: PositiveFloat = 0.001
    """Load cell 2 (extension side) scale, N per count."""
    loadcell_offset_counts_1: _I32 = 0
    """Load cell 1 reading at no load, counts."""
    loadcell_offset_counts_2: _I32 = 0
    """Load cell 2 reading at no load, counts."""
    adc_kpa_per_count_flex: PositiveFloat = 200.0 / 1023.0
    """Flexor regulator pressure feedback scale, kPa per 10-bit ADC count."""
    adc_kpa_per_count_ext: PositiveFloat = 200.0 / 1023.0
    """Extensor regulator pressure feedback scale, kPa per 10-bit ADC count."""
    adc_offset_counts_flex: _ADC_OFFSET = 0
    """Flexor regulator feedback ADC reading at 0 kPa, counts."""
    adc_offset_counts_ext: _ADC_OFFSET = 0
    """Extensor regulator feedback ADC reading at 0 kPa, counts."""

    @field_validator("encoder_sign", mode="before")
    @classmethod
    def _sign_not_bool(cls, value: Any) -> Any:
        if isinstance(value, bool):  # YAML true == 1 would pass the Literal
            raise ValueError(f"must be 1 or -1, got {str(value).lower()}")
        return value


class RigSettings(StrictModel):
    """The rig and its loop (Section III-A: control loop 100 Hz, GUI 30 Hz).

    ``port_url``, ``baud_rate`` and ``calibration`` are the ``serial`` driver's
    (``hardware/firmware/PROTOCOL.md``); the other drivers ignore them. The
    loop runs at 10 Hz to 1 kHz (the serial link carries 1 kHz at 1 Mbaud; the
    default 10 Hz chirp needs 20 Hz); the serial link must move one exchange in
    at most half a loop period, and with the serial rig the loop runs at 20 Hz or more (two
    ticks within the firmware's 100 ms watchdog); the display refreshes at 1-240 Hz.
    """

    driver: Literal["simulated", "serial"] = "simulated"
    """Rig backend: simulated (a simulated participant and rig) or serial (the Arduino rig, hardware/firmware/PROTOCOL.md). Dry runs always use the simulated rig."""
    options: dict[str, Any] = Field(default_factory=dict)
    """Backend options: for serial, timeouts in seconds (see SERIAL_OPTIONS); for simulated, the simulator's keyword options."""
    loop_rate_hz: Annotated[float, Field(ge=10, le=1000, allow_inf_nan=False)] = 100.0
    """Control loop rate, Hz (Section III-A: 100 Hz); 10-1000 Hz."""
    display_rate_hz: Annotated[float, Field(ge=1, le=240, allow_inf_nan=False)] = 30.0
    """Refresh rate of the participant's guide, Hz (Section III-A: 30 Hz); 1-240 Hz."""
    actuator: Literal["small_pouch", "large_pouch"] = "small_pouch"
    """Which soft actuator is worn: small_pouch or large_pouch (Section IV, Fig. 5b)."""
    springs: bool = False
    """Whether the wrist springs are fitted (study 2 uses them, Section V-A)."""
    hardware_max_pressure_kpa: Annotated[float, Field(gt=0, le=REGULATOR_MAX_KPA, allow_inf_nan=False)] = 200.0
    """Regulator full scale (Festo VEAB-L-26-D9: 0-2 bar, :data:`REGULATOR_MAX_KPA`)."""
    port_url: Annotated[str, Field(min_length=1)] = "/dev/ttyACM0"
    """Where the rig is: a device path, or any pyserial URL (``socket://host:port``, ``loop://``)."""
    baud_rate: Literal[9600, 19200, 38400, 57600, 115200, 230400, 250000, 500000, 1000000] = 115200
    """UART speed; PROTOCOL.md "Baud rate": 115200 carries 100 Hz, 1 kHz needs 1000000."""
    calibration: RigCalibration = Field(default_factory=RigCalibration)
    """Raw-count to unit constants of the serial rig."""

    @model_validator(mode="after")
    def _serial_link(self) -> RigSettings:
        if self.driver != "serial":
            return self
        for key, value in self.options.items():
            if key not in SERIAL_OPTIONS:
                raise LocatedValueError(f"unknown serial rig option '{key}'; options: {', '.join(SERIAL_OPTIONS)}",
                                        ("options", key))
            if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value <= 60:
                raise LocatedValueError(f"must be a number of seconds above 0 and at most 60, got {value!r}",
                                        ("options", key))
        too_slow = serial_loop_too_slow(self.loop_rate_hz)
        if too_slow:
            raise LocatedValueError(too_slow, ("loop_rate_hz",))
        wire_s = SERIAL_BYTES_PER_TICK * 10 / self.baud_rate  # 8N1: 10 bits a byte
        if wire_s > 0.5 / self.loop_rate_hz:
            raise LocatedValueError(
                f"{self.baud_rate} baud moves one exchange ({SERIAL_BYTES_PER_TICK} bytes) in {1e3 * wire_s:.2f} ms, "
                f"over half the {1e3 / self.loop_rate_hz:.2f} ms loop period at {self.loop_rate_hz:g} Hz; "
                "raise baud_rate (PROTOCOL.md: 115200 for 100 Hz, 1000000 for 1 kHz) or lower loop_rate_hz",
                ("baud_rate",),
            )
        return self


class EMGSettings(StrictModel):
    """Surface EMG (Section V-A: Trigno Lite at 1037 Hz on FCU, FCR, ECU, ECR)."""

    driver: Literal["simulated", "trigno", "lsl"] = "simulated"
    """``simulated`` (a dry run's person), ``trigno`` (Delsys Trigno SDK over TCP), ``lsl`` (any EMG stream
    on the lab's Lab Streaming Layer); each device's ``options`` are validated by ``data_schema.emg_devices``."""
    options: dict[str, Any] = Field(default_factory=dict)
    """Device options (trigno: host and ports, see data_schema.emg_devices; lsl: the inlet's stream name and timeouts)."""
    channels: list[str] = Field(default_factory=lambda: list(MUSCLES))
    """Muscles recorded, one channel each, in the device's sensor order (Section V-A: FCU, FCR, ECU, ECR)."""
    rate_hz: Annotated[float, Field(ge=100, le=20_000, allow_inf_nan=False)] = 1037.0
    """Samples per second; at least 100 Hz so the 20 Hz edge of the envelope's band-pass exists."""
    metadata: EMGMetadata = Field(default_factory=EMGMetadata)
    """Placement, reference, power line, hardware filters, each muscle's site (BIDS ``_emg.json``)."""

    @field_validator("channels")
    @classmethod
    def _known_unique(cls, value: list[str]) -> list[str]:
        unknown = [c for c in value if c not in MUSCLES]
        if unknown:
            raise LocatedValueError(
                f"unknown EMG channel(s) {unknown}; known: {list(MUSCLES)}", (value.index(unknown[0]),)
            )
        if len(set(value)) != len(value):
            again = next(i for i, c in enumerate(value) if c in value[:i])
            raise LocatedValueError("EMG channels are listed more than once", (again,))
        if not value:
            raise ValueError("at least one EMG channel is needed")
        return value

    @model_validator(mode="after")
    def _device_options(self) -> EMGSettings:
        """A device driver's ``options`` follow its model in :mod:`data_schema.emg_devices`."""
        problem = device_options_problem(self.driver, self.options, self.channels)
        if problem is not None:
            raise LocatedValueError(*problem)
        return self


class ControllerSettings(StrictModel):
    """Assistance and LPV parameters (Eq. 2, Eq. 19-20; DESIGN.md reading of 0.83)."""

    alpha: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.3
    """Assistance factor alpha in (0, 1] (Eq. 2): the fraction of the joint torque the exosuit provides."""
    lpv_gamma: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.83
    """Low-pass pole of the LPV filter for slow motion (rho = 0), in [0, 1) (Eq. 19; 0.83, DESIGN.md)."""
    lpv_lower_deg: NonNegFloat = 5.0
    """|measured angle - output of F(z)| at or below which rho = 0 (the filter low-passes), deg (Eq. 20: 5 deg)."""
    lpv_upper_deg: PositiveFloat = 10.0
    """|measured angle - output of F(z)| at or above which rho = 1 (F(z) passes untouched), deg (Eq. 20: 10 deg)."""
    s3_inverse: S3InverseMethod = DEFAULT_S3_INVERSE
    """How the S3 and D3 models invert their Preisach map (Section III-C): ``swap``, the paper's method, runs the
    swapped Everett surface (angle -> pressure, identified from the same loops); ``exact`` inverts the identified
    forward map numerically, so inverse(forward(u)) = u. The fit table and models.json give both methods'
    inverse-after-forward error on the calibration loops."""

    @model_validator(mode="after")
    def _bounds_ordered(self) -> ControllerSettings:
        if not self.lpv_lower_deg < self.lpv_upper_deg:
            raise LocatedValueError(
                f"lpv_lower_deg ({self.lpv_lower_deg}) must be below lpv_upper_deg ({self.lpv_upper_deg})",
                ("lpv_lower_deg",),
            )
        return self


Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]*$")]
"""A study or block id: it names folders, so letters, digits, '_' and '-', at most 64 characters."""


class _BlockBase(StrictModel):
    id: Name
    """The block's name (letters, digits, '_' and '-'), unique in the protocol; trial folders are named after it."""
    title: str = ""
    """A human-readable title shown to the operator."""

    def check_rig(self, rig: RigSettings) -> None:
        """Refuse values the rig's loop cannot play (Nyquist, samples); most kinds have none."""
        return None


def _with_pauses(n_trials: int, busy_s: float, pause_s: float) -> tuple[int, float]:
    """``(n_trials, busy_s + pauses)``: the planner pauses after every trial of a block but its last."""
    return n_trials, busy_s + (n_trials - 1) * pause_s


def _nyquist_hz(rig: RigSettings) -> float:
    return 0.5 * rig.loop_rate_hz


class InstructionBlock(_BlockBase):
    """Text for the operator and participant; optionally waits for the operator."""

    kind: Literal["instruction"]
    """instruction: a text for the operator and participant."""
    text: Annotated[str, Field(min_length=1)]
    """The instruction text, shown on the operator console and the participant's screen."""
    wait_for_operator: bool = True
    """Wait until the operator confirms before going on."""
    duration_s: PauseS = 0.0
    """How long the text is shown at least, s."""

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan (pauses between its trials included)."""
        return 1, self.duration_s


class RestBlock(_BlockBase):
    kind: Literal["rest"]
    """rest: the participant rests, actuators vented."""
    duration_s: DurationS
    """Length of the rest, s."""

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan."""
        return 1, self.duration_s


class PressureRangeBlock(_BlockBase):
    """Per-user maximum operating pressures (Section III-B-1: "maximum operating
    pressures calibrated for each user"). Pressure is ramped on each side until
    the wrist reaches ``target_angle_deg`` or ``ceiling_kpa``."""

    kind: Literal["pressure_range"]
    """pressure_range: find the per-user maximum pressures (Section III-B-1)."""
    ceiling_kpa: PositiveFloat = 100.0
    """Highest pressure tried on each side, kPa."""
    ramp_rate_kpa_s: PositiveFloat = 10.0
    """How fast the pressure is ramped, kPa/s."""
    target_angle_deg: AngleDeg = 30.0
    """The ramp on a side stops when the wrist reaches this angle, deg."""

    @property
    def planned_duration_s(self) -> float:
        """``2 (ceiling / ramp rate + vent)``: an upper bound, a ramp stops at the target angle."""
        return 2.0 * (self.ceiling_kpa / self.ramp_rate_kpa_s + PRESSURE_RANGE_VENT_S)

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan."""
        return 1, self.planned_duration_s


class CalibrationBlock(_BlockBase):
    """Calibration excitation of Section III-B: four concentric loops of 20 s
    (major + three minor) then a 60 s logarithmic chirp up to 10 Hz (140 s)."""

    kind: Literal["calibration"]
    """calibration: hysteresis loops and a chirp for identification (Section III-B)."""
    loops: Annotated[int, Field(ge=2, le=8)] = 4
    """Number of concentric hysteresis loops (major plus minor), 2-8 (Section III-B: 4)."""
    loop_period_s: DurationS = 20.0
    """Length of each loop, s (Section III-B: 20 s)."""
    chirp_start_hz: Annotated[float, Field(ge=0.001, allow_inf_nan=False)] = 0.1
    """At least 1 mHz: lower, ``chirp_end_hz / chirp_start_hz`` overflows the chirp's phase."""
    chirp_end_hz: Annotated[float, Field(ge=MIN_CHIRP_END_HZ, allow_inf_nan=False)] = 10.0
    """Highest chirp frequency, Hz (Section III-B: 10 Hz); below the loop's Nyquist frequency."""
    chirp_duration_s: DurationS = 60.0
    """Length of the logarithmic chirp, s (Section III-B: 60 s)."""
    chirp_amplitude_fraction: Annotated[float, Field(ge=0.25, le=1)] = 0.5
    """Of the per-user range, 0.25-1: a smaller chirp moves the wrist within its angle noise and P(z)
    cannot be identified (the simulated wrist's identification fails at 0.15)."""

    @model_validator(mode="after")
    def _band(self) -> CalibrationBlock:
        if not self.chirp_start_hz < self.chirp_end_hz:
            raise LocatedValueError("chirp_start_hz must be below chirp_end_hz", ("chirp_start_hz",))
        if self.planned_duration_s > MAX_CALIBRATION_S:
            raise LocatedValueError(
                f"the calibration lasts {self.planned_duration_s:.6g} s (loops * loop_period_s + chirp_duration_s); "
                f"at most {MAX_CALIBRATION_S:g} s, it is identified in memory", ("loop_period_s",))
        return self

    @property
    def planned_duration_s(self) -> float:
        """``loops * loop_period_s + chirp_duration_s`` (Section III-B: 4 x 20 s + 60 s = 140 s)."""
        return self.loops * self.loop_period_s + self.chirp_duration_s

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan."""
        return 1, self.planned_duration_s

    def check_rig(self, rig: RigSettings) -> None:
        """The excitation must be playable and identifiable at the loop rate (controller.excitation)."""
        nyquist, rate = _nyquist_hz(rig), rig.loop_rate_hz
        if self.chirp_end_hz >= nyquist:
            raise LocatedValueError(
                f"chirp_end_hz {self.chirp_end_hz:g} Hz is not below the Nyquist frequency {nyquist:g} Hz "
                f"of the {rate:g} Hz loop (rig.loop_rate_hz)", ("chirp_end_hz",))
        for name, need in (("loop_period_s", MIN_LOOP_SAMPLES), ("chirp_duration_s", MIN_CHIRP_SAMPLES)):
            if getattr(self, name) * rate < need:
                raise LocatedValueError(
                    f"{name} {getattr(self, name):g} s is {getattr(self, name) * rate:.3g} ticks of the {rate:g} Hz "
                    f"loop; identification needs at least {need} (at least {need / rate:g} s)", (name,))


class MVCBlock(_BlockBase):
    """Maximal voluntary contractions, isometric flexion and extension (Section V-A)."""

    kind: Literal["mvc"]
    """mvc: maximal voluntary contractions (Section V-A)."""
    directions: list[Literal["flexion", "extension"]] = Field(
        default_factory=lambda: ["flexion", "extension"], min_length=1
    )
    """Directions of the isometric contractions: flexion, extension."""
    repetitions: Count = 3
    """Contractions per direction."""
    duration_s: Annotated[float, Field(ge=1, le=120, allow_inf_nan=False)] = 5.0
    """1-120 s: the envelope needs 0.6 s of EMG (studyrunner.mvc) and the trial's EMG is kept in memory."""
    rest_s: PauseS = 10.0
    """Rest after each contraction, s."""

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan (pauses between its trials included)."""
        n = self.repetitions * len(self.directions)
        return _with_pauses(n, n * self.duration_s, self.rest_s)


class FrequencySpec(StrictModel):
    frequency_hz: PositiveFloat
    """Frequency of the sinusoid, Hz (Section IV-A: 0.1, 1.0, 2.0 Hz)."""
    duration_s: DurationS
    """Length of a trial at this frequency, s."""


class FeedforwardTrackingBlock(_BlockBase):
    """Study 1 (Section IV-A): sinusoids of ``amplitude_deg`` driven open-loop
    by each model's inverse; participant relaxed."""

    kind: Literal["feedforward_tracking"]
    """feedforward_tracking: study 1 sinusoids driven open-loop by each model's inverse (Section IV-A)."""
    amplitude_deg: AngleDeg = 20.0
    """Amplitude of the reference sinusoid, deg."""
    frequencies: list[FrequencySpec] = Field(min_length=1, max_length=100)
    """The sinusoids, each with its frequency and trial length."""
    models: list[ModelName] = Field(default_factory=lambda: list(MODEL_NAMES), min_length=1)
    """The inverse models compared: any of S1-S3 (static) and D1-D3 (dynamic)."""
    trials_per_model: Count = 1
    """Trials per model and frequency."""
    model_order: OrderSpec = Field(default_factory=OrderSpec)
    """Order of the models."""
    frequency_order: OrderSpec = Field(default_factory=OrderSpec)
    """Order of the frequencies."""
    mix_frequencies: bool = False
    """When true, all (frequency, model) pairs are ordered together by
    ``model_order`` instead of frequency by frequency."""
    rest_between_s: PauseS = 0.0
    """Rest between trials, s."""

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan (pauses between its trials included)."""
        per_frequency = len(self.models) * self.trials_per_model
        busy_s = per_frequency * sum(spec.duration_s for spec in self.frequencies)
        return _with_pauses(per_frequency * len(self.frequencies), busy_s, self.rest_between_s)

    def check_rig(self, rig: RigSettings) -> None:
        """Each sinusoid must be below the Nyquist frequency of the loop that plays it."""
        for i, spec in enumerate(self.frequencies):
            if spec.frequency_hz >= _nyquist_hz(rig):
                raise LocatedValueError(
                    f"frequency_hz {spec.frequency_hz:g} Hz is not below the Nyquist frequency "
                    f"{_nyquist_hz(rig):g} Hz of the {rig.loop_rate_hz:g} Hz loop (rig.loop_rate_hz)",
                    ("frequencies", i, "frequency_hz"))

    @model_validator(mode="after")
    def _check(self) -> FeedforwardTrackingBlock:
        _no_duplicates([f.frequency_hz for f in self.frequencies], "frequencies", subfield="frequency_hz")
        _no_duplicates(self.models, "models")
        _order_names(self.model_order, self.models, "model_order")
        _order_values(self.frequency_order, [f.frequency_hz for f in self.frequencies], "Hz", "frequency_order")
        if self.mix_frequencies and self.frequency_order != OrderSpec():
            raise LocatedValueError(
                "frequency_order has no effect with mix_frequencies: true (model_order then orders "
                "every (frequency, model) pair); remove it or set mix_frequencies: false",
                ("frequency_order",),
            )
        return self


class SpeedSpec(StrictModel):
    speed_dps: PositiveFloat
    """Speed of the triangular wave, deg/s (Section V-A: 8, 40, 80, 120 deg/s)."""
    duration_s: DurationS
    """Length of a trial at this speed, s."""
    extra_conditions: list[Condition] = Field(default_factory=list)
    """Conditions run at this speed only (Section V-A: dynamic without the LPV
    filter at 8 deg/s); they join the ordering of that speed."""


class AssistedTrackingBlock(_BlockBase):
    """Study 2 (Section V-A): triangular waves of ``amplitude_deg`` at each speed,
    each condition ``trials_per_condition`` times."""

    kind: Literal["assisted_tracking"]
    """assisted_tracking: study 2 triangular waves tracked by the participant with assistance (Section V-A)."""
    amplitude_deg: AngleDeg = 20.0
    """Amplitude of the triangular wave, deg."""
    speeds: list[SpeedSpec] = Field(min_length=1, max_length=100)
    """The speeds, each with its trial length."""
    conditions: list[Condition] = Field(min_length=1)
    """Assistance conditions: none, static, dynamic, dynamic_nolpv."""
    trials_per_condition: Count = 3
    """Trials per condition and speed."""
    condition_order: OrderSpec = Field(default_factory=OrderSpec)
    """Order of the conditions."""
    speed_order: OrderSpec = Field(default_factory=OrderSpec)
    """Order of the speeds."""
    rest_between_s: PauseS = 0.0
    """Rest between trials, s."""

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan (pauses between its trials included)."""
        counts = [(len(self.conditions) + len(spec.extra_conditions)) * self.trials_per_condition
                  for spec in self.speeds]
        busy_s = sum(n * spec.duration_s for n, spec in zip(counts, self.speeds, strict=True))
        return _with_pauses(sum(counts), busy_s, self.rest_between_s)

    def check_rig(self, rig: RigSettings) -> None:
        """A triangle's period ``4 A / v`` must span at least two loop ticks (Nyquist)."""
        for i, spec in enumerate(self.speeds):
            fastest = 2.0 * self.amplitude_deg * rig.loop_rate_hz
            if spec.speed_dps > fastest:
                raise LocatedValueError(
                    f"speed_dps {spec.speed_dps:g}: a {self.amplitude_deg:g} deg triangle at this speed repeats "
                    f"faster than the Nyquist frequency of the {rig.loop_rate_hz:g} Hz loop "
                    f"(at most {fastest:g} deg/s)", ("speeds", i, "speed_dps"))

    @model_validator(mode="after")
    def _check(self) -> AssistedTrackingBlock:
        _no_duplicates(self.conditions, "conditions")
        _no_duplicates([s.speed_dps for s in self.speeds], "speeds", subfield="speed_dps")
        every = set(self.conditions)
        for i, spec in enumerate(self.speeds):
            _no_duplicates(spec.extra_conditions, "extra_conditions", ("speeds", i, "extra_conditions"))
            dup = set(spec.extra_conditions) & set(self.conditions)
            if dup:
                where = next(k for k, c in enumerate(spec.extra_conditions) if c in dup)
                raise LocatedValueError(
                    f"speed {spec.speed_dps:g} deg/s lists {sorted(dup)} as extra although "
                    "they are already in 'conditions'",
                    ("speeds", i, "extra_conditions", where),
                )
            every |= set(spec.extra_conditions)
        _order_names(self.condition_order, sorted(every), "condition_order")
        _order_values(self.speed_order, [s.speed_dps for s in self.speeds], "dps", "speed_order")
        return self


class TargetReachingBlock(_BlockBase):
    """Target reaching (Section V-A): targets advance after ``dwell_s`` within
    ``tolerance_deg``; each target ``repeats`` times in a shuffled order."""

    kind: Literal["target_reaching"]
    """target_reaching: reach and hold targets with assistance (Section V-A)."""
    targets_deg: list[Annotated[float, Field(ge=-WRIST_RANGE_DEG, le=WRIST_RANGE_DEG, allow_inf_nan=False)]] = Field(
        min_length=1, max_length=MAX_TARGETS_PER_TRIAL)
    """Target angles, deg (flexion positive)."""
    repeats: Count = 3
    """How often each target appears in a trial."""
    tolerance_deg: AngleDeg = 2.5
    """How close to the target counts as reached, deg."""
    dwell_s: DurationS = 0.5
    """Shorter than ``timeout_s``, or no target could ever be reached."""
    timeout_s: DurationS = 15.0
    """Per target: when it passes, the next target is shown and a timeout logged."""
    target_order: OrderSpec = Field(default_factory=lambda: OrderSpec(mode="shuffled", repetitions="interleaved"))
    """Order of the targets within one trial: ``interleaved`` (the default) visits
    every target once per round, ``repeats`` rounds; ``blocked`` keeps each
    target's repeats together."""
    conditions: list[Condition] = Field(default_factory=lambda: ["none", "static", "dynamic"], min_length=1)
    """Assistance conditions: none, static, dynamic, dynamic_nolpv."""
    trials_per_condition: Count = 3
    """Trials per condition."""
    condition_order: OrderSpec = Field(default_factory=OrderSpec)
    """Order of the conditions."""
    rest_between_s: PauseS = 0.0
    """Rest between trials, s."""

    def plan_size(self) -> tuple[int, float]:
        """``(trials, planned seconds)`` of this block in a plan: each trial ``len(targets) * repeats``
        timeouts (an upper bound), pauses between its trials included."""
        n = len(self.conditions) * self.trials_per_condition
        return _with_pauses(n, n * self.targets_per_trial * self.timeout_s, self.rest_between_s)

    @property
    def targets_per_trial(self) -> int:
        """Targets one trial shows, ``len(targets_deg) * repeats`` (at most :data:`MAX_TARGETS_PER_TRIAL`)."""
        return len(self.targets_deg) * self.repeats

    @model_validator(mode="after")
    def _check(self) -> TargetReachingBlock:
        if not self.dwell_s < self.timeout_s:
            raise LocatedValueError(
                f"dwell_s {self.dwell_s:g} s must be shorter than timeout_s {self.timeout_s:g} s, "
                "or every target times out before it can be reached", ("dwell_s",))
        _no_duplicates(self.targets_deg, "targets_deg")
        _no_duplicates(self.conditions, "conditions")
        _order_names(self.condition_order, self.conditions, "condition_order")
        if self.target_order.first or self.target_order.last:
            which = "first" if self.target_order.first else "last"
            raise LocatedValueError("target_order does not take 'first' or 'last'", ("target_order", which))
        return self


Block = Annotated[
    InstructionBlock
    | RestBlock
    | PressureRangeBlock
    | CalibrationBlock
    | MVCBlock
    | FeedforwardTrackingBlock
    | AssistedTrackingBlock
    | TargetReachingBlock,
    Field(discriminator="kind"),
]

BLOCK_KINDS: tuple[str, ...] = (
    "instruction",
    "rest",
    "pressure_range",
    "calibration",
    "mvc",
    "feedforward_tracking",
    "assisted_tracking",
    "target_reaching",
)


class Protocol(StrictModel):
    """A whole study protocol: what runs, in which order, with which rig."""

    study_id: Name
    """The study's name (letters, digits, '_' and '-'); the data folder <data>/<study_id>/ is named after it."""
    version: Annotated[str, Field(min_length=1)]
    """The protocol's version, recorded in every session."""
    description: str = ""
    """Free text describing the study."""
    seed: int | None = None
    """Optional protocol seed mixed into every participant's ordering."""
    rig: RigSettings = Field(default_factory=RigSettings)
    """The rig and its control loop."""
    emg: EMGSettings | None = None
    """Surface EMG recording; leave out for a study without EMG."""
    lsl: LSLOutletSettings = Field(default_factory=LSLOutletSettings)
    """Lab Streaming Layer outlets of the session (kinematics, EMG, markers); off by default."""
    display: DisplaySettings = Field(default_factory=DisplaySettings)
    """The participant's guide: screen, colours, marker sizes, countdown and texts (``data_schema.display_settings``)."""
    controller: ControllerSettings = Field(default_factory=ControllerSettings)
    """Assistance and LPV filter parameters."""
    participant_info: list[ParticipantField] = Field(default_factory=list, max_length=100)
    """What ``studyrunner run`` collects about each participant (``data_schema.participant_info``)."""
    blocks: list[Block] = Field(min_length=1)
    """The blocks of the session, run in this order."""

    @model_validator(mode="after")
    def _check(self) -> Protocol:
        _unique_ids(self.blocks)
        _no_duplicates([f.name for f in self.participant_info], "participant_info", subfield="name")
        for i, block in enumerate(self.blocks):
            try:
                self._check_block(block)
                block.check_rig(self.rig)
            except LocatedValueError as error:
                raise LocatedValueError(str(error), ("blocks", i, *error.loc)) from None
        _check_block_order(self.blocks)
        _check_plan_size(self.blocks)
        for i, block in enumerate(self.blocks):  # after the plan's bounds, which say the planned totals
            if isinstance(block, TargetReachingBlock) and block.targets_per_trial > MAX_TARGETS_PER_TRIAL:
                raise LocatedValueError(
                    f"each trial would show {block.targets_per_trial} targets ({len(block.targets_deg)} targets x "
                    f"{block.repeats} repeats); a trial shows at most {MAX_TARGETS_PER_TRIAL}",
                    ("blocks", i, "repeats"))
        return self

    def _check_block(self, block: Any) -> None:
        limit = self.rig.hardware_max_pressure_kpa
        if isinstance(block, PressureRangeBlock) and block.ceiling_kpa > limit:
            raise LocatedValueError(
                f"block '{block.id}': ceiling_kpa {block.ceiling_kpa:g} is above the rig's "
                f"hardware_max_pressure_kpa {limit:g}",
                ("ceiling_kpa",),
            )
        if isinstance(block, MVCBlock) and self.emg is None:
            raise LocatedValueError(f"block '{block.id}' records MVCs but the protocol has no 'emg' section", ("kind",))


def _unique_ids(blocks: list[Any]) -> None:
    seen: dict[str, int] = {}
    for i, block in enumerate(blocks):
        if block.id in seen:
            raise LocatedValueError(
                f"block id '{block.id}' is used more than once (already by blocks.{seen[block.id]})",
                ("blocks", i, "id"),
            )
        seen[block.id] = i


def _check_block_order(blocks: list[Any]) -> None:
    """Models come from a calibration before the blocks that use them; a calibration needs a pressure range."""
    kinds = [b.kind for b in blocks]
    first_calibration = kinds.index("calibration") if "calibration" in kinds else len(kinds)
    needs_models = {"feedforward_tracking", "assisted_tracking", "target_reaching"}
    for i, block in enumerate(blocks[:first_calibration]):
        if block.kind in needs_models and _needs_model(block):
            raise LocatedValueError(
                f"block '{block.id}' needs identified models but no calibration block comes before it",
                ("blocks", i, "kind"),
            )
    if first_calibration < len(kinds) and "pressure_range" not in kinds[:first_calibration]:
        raise LocatedValueError(
            "a calibration block needs a pressure_range block before it", ("blocks", first_calibration, "kind")
        )


def _check_plan_size(blocks: list[Any]) -> None:
    """The plan's size, from each block's ``plan_size()``, within :data:`MAX_PLAN_TRIALS` and
    :data:`MAX_PLAN_DURATION_S`; the error points at the block that crosses a bound."""
    sizes = [block.plan_size() for block in blocks]
    n_total, s_total = sum(n for n, _ in sizes), sum(s for _, s in sizes)
    if n_total <= MAX_PLAN_TRIALS and s_total <= MAX_PLAN_DURATION_S:
        return
    n_run, s_run = 0, 0.0
    for i, (n, seconds) in enumerate(sizes):
        n_run, s_run = n_run + n, s_run + seconds
        if n_run > MAX_PLAN_TRIALS or s_run > MAX_PLAN_DURATION_S:
            raise LocatedValueError(
                f"the plan has {n_total} trials and {s_total / 3600:.4g} h of planned time (block "
                f"'{blocks[i].id}': {n} trials, {seconds / 3600:.4g} h); a session plans at most "
                f"{MAX_PLAN_TRIALS} trials and {MAX_PLAN_DURATION_S / 3600:g} h",
                ("blocks", i),
            )


def _needs_model(block: Any) -> bool:
    if isinstance(block, FeedforwardTrackingBlock):
        return True
    conditions = set(getattr(block, "conditions", []))
    for spec in getattr(block, "speeds", []):
        conditions |= set(spec.extra_conditions)
    return bool(conditions - {"none"})


def _no_duplicates(
    values: list[Any], name: str, prefix: tuple[str | int, ...] | None = None, subfield: str | None = None
) -> None:
    """Reject repeated values; the error points at the second occurrence (linear in the list's length)."""
    seen: set[Any] = set()
    for again, value in enumerate(values):
        if value in seen:
            counts = Counter(values)
            dup = sorted((v for v, c in counts.items() if c > 1), key=str)
            loc = (*(prefix if prefix is not None else (name,)), again, *((subfield,) if subfield else ()))
            raise LocatedValueError(f"{name} lists {dup} more than once", loc)
        seen.add(value)


def _order_names(order: OrderSpec, allowed: list[str], name: str) -> None:
    for part in ("first", "last"):
        for k, x in enumerate(getattr(order, part)):
            if x not in allowed:
                raise LocatedValueError(
                    f"{name} names {x!r}, which the block does not run (runs {list(allowed)})",
                    (name, part, k),
                )


def _order_values(order: OrderSpec, values: list[float], unit: str, name: str) -> None:
    for part in ("first", "last"):
        for k, x in enumerate(getattr(order, part)):
            if not any(order_value_matches(x, v, unit) for v in values):
                raise LocatedValueError(
                    f"{name} names {x!r}, which is not one of the block's values "
                    f"{[f'{v:g}{unit}' for v in values]}",
                    (name, part, k),
                )

