# expect: blocks.1.chirp_start_hz | chirp_start_hz must be below chirp_end_hz
study_id: t
version: "1"
blocks:
  - {id: pr, kind: pressure_range}
  - id: cal
    kind: calibration
    chirp_start_hz: 20   #< 20
    chirp_end_hz: 10
