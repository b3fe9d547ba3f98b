# expect: rig.springs | must be true or false
study_id: t
version: "1"
rig:
  springs: 1   #< 1
blocks:
  - {id: r, kind: rest, duration_s: 5}
