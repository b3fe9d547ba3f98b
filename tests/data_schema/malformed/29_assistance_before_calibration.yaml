# expect: blocks.0.kind | needs identified models but no calibration block comes before it
study_id: t
version: "1"
blocks:
  - id: reach
    kind: target_reaching   #< target_reaching
    targets_deg: [-10, 10]
    conditions: [none, static]
