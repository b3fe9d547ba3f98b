# expect: study_id | is not a valid name
study_id: my study   #< my study
version: "1"
blocks:
  - {id: r, kind: rest, duration_s: 5}
