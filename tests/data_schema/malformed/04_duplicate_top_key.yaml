# expect: study_id | duplicate key 'study_id'
study_id: t
version: "1"
study_id: u   #<
blocks:
  - {id: r, kind: rest, duration_s: 5}
