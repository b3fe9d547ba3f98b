# expect: blocks.0.targets_deg.2 | targets_deg lists [10.0] more than once
study_id: t
version: "1"
blocks:
  - id: reach
    kind: target_reaching
    targets_deg:
      - -10
      - 10
      - 10   #< 10
    conditions: [none]
