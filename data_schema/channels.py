"""Names and units of every recorded stream column (DESIGN.md "Session data")."""
from __future__ import annotations

__all__ = [
    "MUSCLES",
    "KIN_COLUMNS",
    "KIN_PHYSICAL_BOUNDS",
    "EMG_PHYSICAL_BOUND_MV",
    "KIN_UNITS",
    "EMG_UNIT",
    "EMG_TIME_COLUMNS",
    "EMG_TIME_UNITS",
    "LAW_SIGNAL_COLUMNS",
    "MODEL_NAMES",
    "CONDITIONS",
]

MUSCLES: tuple[str, ...] = ("FCU", "FCR", "ECU", "ECR")
"""Surface EMG channels of Section V-A: two wrist flexors, two extensors."""

MODEL_NAMES: tuple[str, ...] = ("S1", "S2", "S3", "D1", "D2", "D3")
"""Study 1 models (Section IV-A): static maps S1-S3, dynamic Hammerstein D1-D3."""

CONDITIONS: tuple[str, ...] = ("none", "static", "dynamic", "dynamic_nolpv")
"""Study 2 control conditions (Section V-A)."""

LAW_SIGNAL_COLUMNS: tuple[str, ...] = ("inv_out", "filt_out", "rho")
"""Internal signals every control law exposes (NaN where a law has none):
``inv_out`` output of F(z) in degrees, ``filt_out`` output of H(z, rho) in
degrees, ``rho`` the LPV scheduling variable of Eq. 20."""

KIN_COLUMNS: tuple[str, ...] = (
    "t",
    "seq",
    "target_deg",
    "theta_deg",
    "u_kpa",
    "p_flex_cmd_kpa",
    "p_ext_cmd_kpa",
    "p_flex_kpa",
    "p_ext_kpa",
    "torque_nm",
    "inv_out",
    "filt_out",
    "rho",
    "overrun",
    "rig_flags",
)
"""Columns of ``kin.tsv`` in this order (sessions written before 2026-12-24 end at ``overrun``)."""

KIN_UNITS: dict[str, str] = {
    "t": "s",
    "seq": "1",
    "target_deg": "deg",
    "theta_deg": "deg",
    "u_kpa": "kPa (signed: >0 flexor, <0 extensor)",
    "p_flex_cmd_kpa": "kPa",
    "p_ext_cmd_kpa": "kPa",
    "p_flex_kpa": "kPa",
    "p_ext_kpa": "kPa",
    "torque_nm": "N m (>0 flexion)",
    "inv_out": "deg",
    "filt_out": "deg",
    "rho": "1",
    "overrun": "1 (1 when this tick started late by more than one period)",
    "rig_flags": "1 (the rig's status bits with this sample, data_schema.rig.RigFlag: 1 vented, 2 watchdog vent, "
                 "4 encoder fault, 8 pressure fault, 16 load-cell fault, 32 joint limit, 64 command clamped)",
}

KIN_PHYSICAL_BOUNDS: dict[str, float] = {"u_kpa": 1000.0, "theta_deg": 360.0, "target_deg": 360.0,
                                          "torque_nm": 1000.0}
"""Largest magnitude a ``kin.tsv`` column can physically hold (no pouch of the rig reaches 1000 kPa, a
wrist angle is within a turn, no wrist gives 1000 N m): a value beyond it is a damaged file."""

EMG_UNIT = "mV"

EMG_PHYSICAL_BOUND_MV = 1000.0
"""Largest magnitude of a raw surface EMG sample: amplifiers saturate in the tens of mV (the Trigno's
range is +-11 mV); a value beyond it is a damaged file."""

EMG_TIME_COLUMNS: tuple[str, ...] = ("t", "sample_index", "source_time_s")
"""The first columns of ``emg.tsv``, before one column per muscle: ``t`` the sample's time
on the loop clock (s since the trial's first tick, DESIGN.md), ``sample_index`` the device's
own sample counter since the EMG source started, ``source_time_s`` the sample's time on the
device's clock (``sample_index / rate`` for a counter device, the LSL timestamp for an LSL
stream). ``trial.json`` ``emg_clock`` says how ``source_time_s`` was mapped onto ``t``, so
the times can be re-derived offline. Sessions written before these columns existed have
only ``t``."""

EMG_TIME_UNITS: dict[str, str] = {"t": "s", "sample_index": "1", "source_time_s": "s (device clock)"}
