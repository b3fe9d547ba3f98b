# expect: <root> | top level must be a mapping
- study_id: t   #<
- version: "1"
