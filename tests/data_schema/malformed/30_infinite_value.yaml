# expect: blocks.0.duration_s | must be a finite number
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duration_s: .inf   #< .inf
