# expect: blocks.0.duration_s | must be a number
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duration_s: "30"   #< "30"
