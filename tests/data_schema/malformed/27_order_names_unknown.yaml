# expect: blocks.2.condition_order.last.0 | condition_order names 'dynamic_nolpv', which the block does not run
study_id: t
version: "1"
blocks:
  - {id: pr, kind: pressure_range}
  - {id: cal, kind: calibration}
  - id: tr
    kind: assisted_tracking
    speeds: [{speed_dps: 8, duration_s: 30}]
    conditions: [none, static]
    condition_order:
      first: [none]
      last: [dynamic_nolpv]   #< dynamic_nolpv
