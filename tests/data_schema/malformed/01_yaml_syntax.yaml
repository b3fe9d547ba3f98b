# expect: <root> | YAML syntax error
study_id: t
version: "1"
  blocks: []   #<
