# expect: rig.loop_rate_hz | it would vent between ticks; use loop_rate_hz >= 20
study_id: t
version: "1"
rig:
  driver: serial
  loop_rate_hz: 15   #< 15
blocks:
  - {id: r, kind: rest, duration_s: 5}
