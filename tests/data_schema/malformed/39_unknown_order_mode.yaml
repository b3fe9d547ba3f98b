# expect: blocks.0.condition_order.mode | unknown order mode 'random'; valid: fixed, shuffled, latin_square
study_id: t
version: "1"
blocks:
  - id: reach
    kind: target_reaching
    targets_deg: [-10, 10]
    conditions: [none]
    condition_order: {mode: random}   #< random
