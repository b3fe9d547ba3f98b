# expect: blocks.0.repetitions | must be a whole number
study_id: t
version: "1"
emg: {}
blocks:
  - id: m
    kind: mvc
    repetitions: 2.5   #< 2.5
