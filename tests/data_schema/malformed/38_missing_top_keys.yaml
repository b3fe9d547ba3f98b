# expect: version | required key 'version' is missing
study_id: t   #< study_id
blocks:
  - {id: r, kind: rest, duration_s: 5}
