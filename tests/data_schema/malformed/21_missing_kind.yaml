# expect: blocks.0.kind | block has no 'kind'; add one of: instruction, rest, pressure_range
study_id: t
version: "1"
blocks:
  - id: r   #< id
    duration_s: 5
