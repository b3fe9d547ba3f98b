# expect: blocks.0.duration_s | required key 'duration_s' is missing
study_id: t
version: "1"
blocks:
  - id: r   #< id
    kind: rest
