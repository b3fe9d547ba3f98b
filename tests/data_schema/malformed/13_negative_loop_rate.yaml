# expect: rig.loop_rate_hz | must be greater than 0
study_id: t
version: "1"
rig:
  loop_rate_hz: -100   #< -100
blocks:
  - {id: r, kind: rest, duration_s: 5}
