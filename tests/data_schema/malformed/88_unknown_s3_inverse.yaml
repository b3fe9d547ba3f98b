# expect: controller.s3_inverse | unknown value 'newton'; valid: swap, exact
study_id: t
version: "1"
controller:
  s3_inverse: newton   #< newton
blocks:
  - {id: r, kind: rest, duration_s: 5}
