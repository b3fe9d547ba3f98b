# expect: blocks.0.ceiling_kpa | ceiling_kpa 250 is above the rig's hardware_max_pressure_kpa 200
study_id: t
version: "1"
rig: {hardware_max_pressure_kpa: 200}
blocks:
  - id: pr
    kind: pressure_range
    ceiling_kpa: 250   #< 250
