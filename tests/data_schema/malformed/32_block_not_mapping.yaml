# expect: blocks.0 | must be a mapping
study_id: t
version: "1"
blocks:
  - rest   #< rest
