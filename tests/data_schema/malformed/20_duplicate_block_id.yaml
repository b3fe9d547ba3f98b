# expect: blocks.1.id | block id 'r' is used more than once
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duration_s: 5
  - id: r   #< r
    kind: rest
    duration_s: 6
