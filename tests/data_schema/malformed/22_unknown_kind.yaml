# expect: blocks.0.kind | unknown block kind 'calibrate'; kinds: instruction, rest, pressure_range, calibration, mvc, feedforward_tracking, assisted_tracking, target_reaching (did you mean 'calibration'?)
study_id: t
version: "1"
blocks:
  - id: c
    kind: calibrate   #< calibrate
