# expect: blocks.0.rest_s | must be a number, got nothing (the value is empty)
study_id: t
version: "1"
emg: {}
blocks:
  - id: m
    kind: mvc
    rest_s:   #<
