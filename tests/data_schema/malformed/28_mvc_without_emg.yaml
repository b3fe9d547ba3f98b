# expect: blocks.0.kind | records MVCs but the protocol has no 'emg' section
study_id: t
version: "1"
blocks:
  - id: m
    kind: mvc   #< mvc
