# expect: blocks.0.models.2 | unknown model name 'D4'; valid: S1, S2, S3, D1, D2, D3
study_id: t
version: "1"
blocks:
  - id: ff
    kind: feedforward_tracking
    frequencies: [{frequency_hz: 1.0, duration_s: 10}]
    models: [S1, D1, D4]   #< D4
