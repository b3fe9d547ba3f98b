# expect: blocks.0.conditions.1 | unknown condition 'dinamic'; valid: none, static, dynamic, dynamic_nolpv
study_id: t
version: "1"
blocks:
  - id: tr
    kind: assisted_tracking
    speeds: [{speed_dps: 8, duration_s: 30}]
    conditions:
      - none
      - dinamic   #< dinamic
