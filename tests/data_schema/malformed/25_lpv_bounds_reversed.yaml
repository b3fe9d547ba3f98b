# expect: controller.lpv_lower_deg | must be below lpv_upper_deg
study_id: t
version: "1"
controller:
  lpv_lower_deg: 12   #< 12
  lpv_upper_deg: 10
blocks:
  - {id: r, kind: rest, duration_s: 5}
