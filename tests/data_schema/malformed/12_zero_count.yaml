# expect: blocks.0.repetitions | must be greater than 0
study_id: t
version: "1"
emg: {}
blocks:
  - id: m
    kind: mvc
    repetitions: 0   #< 0
