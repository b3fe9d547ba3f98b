# expect: blocks.0.duration_s | must be greater than 0
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duration_s: -5   #< -5
