# expect: blocks.2.frequency_order.first.0 | frequency_order names '0.5', which is not one of the block's values
study_id: t
version: "1"
blocks:
  - {id: pr, kind: pressure_range}
  - {id: cal, kind: calibration}
  - id: ff
    kind: feedforward_tracking
    frequencies: [{frequency_hz: 0.1, duration_s: 30}, {frequency_hz: 1.0, duration_s: 10}]
    frequency_order:
      first: ["0.5"]   #< "0.5"
