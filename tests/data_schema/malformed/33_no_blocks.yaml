# expect: blocks | must list at least 1 item
study_id: t
version: "1"
blocks: []   #< []
