# expect: blocks.0.ramp_rate_kpa_s | must be greater than 0
study_id: t
version: "1"
blocks:
  - id: pr
    kind: pressure_range
    ramp_rate_kpa_s: 0   #< 0
