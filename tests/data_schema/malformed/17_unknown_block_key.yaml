# expect: blocks.0.duraton_s | unknown key 'duraton_s' (did you mean 'duration_s'?); allowed keys: id, title, kind, duration_s
study_id: t
version: "1"
blocks:
  - id: r
    kind: rest
    duraton_s: 5   #< duraton_s
