# expect: blocks.2.speeds.0.extra_conditions.0 | lists ['static'] as extra although they are already in 'conditions'
study_id: t
version: "1"
blocks:
  - {id: pr, kind: pressure_range}
  - {id: cal, kind: calibration}
  - id: tr
    kind: assisted_tracking
    speeds:
      - speed_dps: 8
        duration_s: 30
        extra_conditions: [static]   #< static
    conditions: [none, static]
