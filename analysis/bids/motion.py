"""The rig's loop-rate channels of one trial as a BIDS ``motion`` run (``tracksys-rig``).

``_motion.tsv`` holds every column of ``kin.tsv`` in its order, byte for byte as the
runner wrote it (no header, as BIDS motion files have none; ``nan`` written ``n/a``), so
the values read back are the session's own. ``_channels.tsv`` types them: the wrist angle
is ``JNTANG`` (deg), the tick time ``t`` is ``LATENCY`` (s since the trial's first tick:
a late tick is visible there), and torque, pressures, the commanded input and the
controller's signals are ``MISC`` channels with their units: they are sampled by the same
rig on the same ticks as the angle, and BIDS keeps the channels of one tracking system
and sampling rate in one motion file.
"""
from __future__ import annotations

__all__ = ["MOTION_CHANNELS", "write_motion_run"]

from pathlib import Path

import numpy as np

from ..errors import BidsExportError
from .files import NA, write_json, write_tsv
from .naming import TRACKSYS

MOTION_CHANNELS: dict[str, tuple[str, str, str, str]] = {
    "t": ("LATENCY", "s", NA, "time of the loop tick, s since the trial's first tick (loop clock)"),
    "seq": ("MISC", NA, NA, "rig sample counter"),
    "target_deg": ("MISC", "deg", "screen_target", "target wrist angle shown to the participant"),
    "theta_deg": ("JNTANG", "deg", "wrist", "wrist flexion angle, absolute encoder (>0 flexion)"),
    "u_kpa": ("MISC", "kPa", "regulators", "commanded signed input u: >0 flexor pouch, <0 extensor pouch (paper Section III-A)"),
    "p_flex_cmd_kpa": ("MISC", "kPa", "flexor_pouch", "pressure set point of the flexor-side regulator"),
    "p_ext_cmd_kpa": ("MISC", "kPa", "extensor_pouch", "pressure set point of the extensor-side regulator"),
    "p_flex_kpa": ("MISC", "kPa", "flexor_pouch", "measured pressure, flexor-side regulator feedback"),
    "p_ext_kpa": ("MISC", "kPa", "extensor_pouch", "measured pressure, extensor-side regulator feedback"),
    "torque_nm": ("MISC", "N.m", "hand_support", "interaction torque from the hand support's load cells (>0 flexion)"),
    "inv_out": ("MISC", "deg", "controller", "output of the approximate inverse F(z) (n/a without a law)"),
    "filt_out": ("MISC", "deg", "controller", "output of the LPV filter H(z, rho) (n/a without one)"),
    "rho": ("MISC", NA, "controller", "LPV scheduling variable rho (paper Eq. 20)"),
    "overrun": ("MISC", NA, NA, "1 when the tick started more than one loop period late"),
    "rig_flags": ("MISC", NA, "rig", "rig status bits with the sample: 1 vented, 2 watchdog vent, 4 encoder fault, "
                  "8 pressure fault, 16 load-cell fault, 32 joint limit, 64 command clamped"),
}
"""``kin.tsv`` column -> (BIDS channel type, units, tracked point, description)."""
_CHANNEL_COLUMNS = ("name", "component", "type", "tracked_point", "units", "description", "sampling_frequency")
_NOT_NUMBERS = (b"-nan", b"nan", b"-inf", b"inf")
_ABSENT_TYPES = ("ACCEL", "ANGACCEL", "GYRO", "MAGN", "ORNT", "POS", "VEL")


def write_motion_run(folder: Path, stem: str, kin_bytes: bytes, t_s: np.ndarray, *, rate_hz: float,
                     simulated: bool, sidecar: dict) -> None:
    """Write ``<stem>_motion.tsv``, ``<stem>_motion.json`` and ``<stem>_channels.tsv`` (``stem`` has the
    ``tracksys`` entity) from ``kin.tsv``'s bytes; ``t_s`` is its parsed ``t`` column."""
    header, _, body = kin_bytes.partition(b"\n")
    columns = header.decode("utf-8").rstrip("\r").split("\t")
    unknown = [c for c in columns if c not in MOTION_CHANNELS]
    if unknown:
        raise BidsExportError(f"kin.tsv column(s) {unknown} have no BIDS motion channel")
    for token in _NOT_NUMBERS:
        body = body.replace(token, NA.encode())
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{stem}_motion.tsv").write_bytes(body if body.endswith(b"\n") else body + b"\n")
    rows = [{"name": c, "component": NA, "type": MOTION_CHANNELS[c][0], "tracked_point": MOTION_CHANNELS[c][2],
             "units": MOTION_CHANNELS[c][1], "description": MOTION_CHANNELS[c][3], "sampling_frequency": rate_hz}
            for c in columns]
    write_tsv(folder / f"{stem}_channels.tsv", _CHANNEL_COLUMNS, rows)
    write_json(folder / f"{stem}_motion.json", _motion_sidecar(sidecar, columns, t_s, rate_hz, simulated))


def _motion_sidecar(task: dict, columns: list[str], t_s: np.ndarray, rate_hz: float, simulated: bool) -> dict:
    types = [MOTION_CHANNELS[c][0] for c in columns]
    span_s = float(t_s[-1] - t_s[0]) if len(t_s) > 1 else 0.0
    return {
        **task,
        "SamplingFrequency": rate_hz,
        "SamplingFrequencyEffective": (len(t_s) - 1) / span_s if span_s > 0 else NA,
        "TrackingSystemName": f"{TRACKSYS}: soft wrist exosuit test rig (wrist encoder, hand-support load cells, "
                              "regulator pressure feedback)" + (", simulated" if simulated else ""),
        "Manufacturer": "n/a (simulated rig, exosuit-studyrunner hardware.sim)" if simulated else "lab-built",
        "ManufacturersModelName": "simulated soft wrist exosuit rig" if simulated else "soft wrist exosuit test rig",
        "RecordingDuration": len(t_s) / rate_hz,
        "MissingValues": NA,
        "MotionChannelCount": len(columns),
        "JNTANGChannelCount": types.count("JNTANG"),
        "LATENCYChannelCount": types.count("LATENCY"),
        "MISCChannelCount": types.count("MISC"),
        **{f"{kind}ChannelCount": 0 for kind in _ABSENT_TYPES},
        "TrackedPointsCount": len({MOTION_CHANNELS[c][2] for c in columns} - {NA}),
    }
