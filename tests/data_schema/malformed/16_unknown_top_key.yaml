# expect: descriptoin | unknown key 'descriptoin' (did you mean 'description'?)
study_id: t
version: "1"
descriptoin: typo   #< descriptoin
blocks:
  - {id: r, kind: rest, duration_s: 5}
