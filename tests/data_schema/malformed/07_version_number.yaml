# expect: version | must be text
study_id: t
version: 1.0   #< 1.0
blocks:
  - {id: r, kind: rest, duration_s: 5}
