# expect: blocks.0.duration_s | duplicate key 'duration_s'
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duration_s: 5
    duration_s: 6   #<
