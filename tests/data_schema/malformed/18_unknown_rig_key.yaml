# expect: rig.spring | did you mean 'springs'?
study_id: t
version: "1"
rig:
  spring: true   #< spring
blocks:
  - {id: r, kind: rest, duration_s: 5}
