# expect: <root> | unsupported YAML
study_id: !!python/object/apply:os.system ["true"]   #< !!python
version: "1"
blocks:
  - {id: r, kind: rest, duration_s: 5}
