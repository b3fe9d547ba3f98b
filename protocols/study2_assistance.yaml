# Study 2: human-in-the-loop controller evaluation (paper Section V-A).
#
# Calibration with the springs in the rig (elevated wrist stiffness), EMG of
# FCU, FCR (flexors) and ECU, ECR (extensors) at 1037 Hz, MVCs in isometric
# flexion and extension, then marker-following of 20 deg triangle waves at
# 8, 40, 80 and 120 deg/s under no control, static (S3) and dynamic (D3 + LPV)
# control, plus dynamic without the LPV filter at 8 deg/s, and finally target
# reaching. Controller: C = (1 - alpha) P^-1 (Eq. 2) with alpha 0.3; LPV filter
# H(z, rho) (Eq. 19-20) with gamma 0.83 between 5 and 10 deg (DESIGN.md).
#
# The paper gives participants "a brief training period ... with the no control
# condition". It is not a recorded block here: an assisted_tracking block with
# only `none` would be analysed as study trials. Do the practice before the
# session starts, or add such a block and exclude it from the analysis.
study_id: study2_assistance
version: "1.0"
description: >-
  Assistance by inverse-plant control (none, static S3, dynamic D3 with LPV
  filter; dynamic without LPV at 8 deg/s) on triangle-wave tracking at
  8-120 deg/s and on target reaching, springs in the rig (Section V-A).

rig:
  driver: simulated            # `serial` on the real rig
  loop_rate_hz: 100
  display_rate_hz: 30
  actuator: small_pouch        # Section V-B: "the pouch actuator with the small geometry"
  springs: true                # Section V-A: calibration and trials with the springs
  hardware_max_pressure_kpa: 200

emg:
  driver: simulated            # `trigno` for the Delsys Trigno Lite
  channels: [FCU, FCR, ECU, ECR]
  rate_hz: 1037
  # How the EMG is recorded (BIDS _emg.json, _channels.tsv); the defaults describe the
  # Trigno Lite set-up of Section V-A. Each muscle's site defaults to data_schema.emg_metadata.
  metadata:
    placement_scheme: Other
    placement_description: >-
      sites found by palpation during resisted wrist flexion and extension; skin cleaned
      with alcohol; one sensor over each muscle belly, its bar across the fibres
    reference: Bipolar
    power_line_frequency_hz: 50
    hardware_high_pass_hz: 20
    hardware_low_pass_hz: 450
    interelectrode_distance_mm: 10
    manufacturer: Delsys
    model_name: Trigno Lite

controller:
  alpha: 0.3                   # Eq. 2; smaller alpha is more assistance
  lpv_gamma: 0.83              # LPV factor of Eq. 19-20 (DESIGN.md reading of 0.83)
  lpv_lower_deg: 5
  lpv_upper_deg: 10
  s3_inverse: swap             # Section III-C: the swapped Everett surface (the paper's S3 inverse)

# Participant metadata asked for at session start (studyrunner run --info KEY=VALUE or
# --info-file; a dry run simulates it); exported to participants.tsv by export-bids.
participant_info:
  - {name: age, type: int, unit: years, minimum: 18, maximum: 100, description: age at the session}
  - {name: sex, type: choice, choices: {F: female, M: male, O: other}, description: sex as reported}
  - {name: handedness, type: choice, choices: {R: right, L: left, A: ambidextrous}}
  - {name: forearm_length_cm, type: float, unit: cm, minimum: 10, maximum: 45,
     description: lateral epicondyle to ulnar styloid of the forearm in the exosuit}
  - {name: notes, type: str, required: false, description: anything the operator wants to keep}

blocks:
  - id: welcome
    kind: instruction
    title: Welcome
    text: >-
      Sit with the dominant forearm in the elbow support and the hand in the
      hand support. In the tracking tasks, move your wrist to follow the marker
      on the screen.

  - id: range
    kind: pressure_range
    title: Per-user pressure range
    ceiling_kpa: 150           # not in the paper; below the 200 kPa regulator limit
    ramp_rate_kpa_s: 10
    target_angle_deg: 30

  - id: relax
    kind: instruction
    title: Calibration
    text: Stay relaxed while we collect the calibration data (about 2.5 minutes).

  # Section III-B: four 20 s concentric loops and a 60 s log chirp to 10 Hz
  # (140 s), here with the springs in the rig.
  - id: calib
    kind: calibration
    loops: 4
    loop_period_s: 20
    chirp_start_hz: 0.1
    chirp_end_hz: 10
    chirp_duration_s: 60

  # MVCs for EMG normalisation "during isometric flexion and extension".
  # Repetitions, hold and rest times are not in the paper.
  - id: mvc
    kind: mvc
    directions: [flexion, extension]
    repetitions: 3
    duration_s: 5
    rest_s: 10

  - id: trackintro
    kind: instruction
    title: Marker following
    text: Follow the marker on the screen with your wrist as closely as you can.

  # Durations are not in the paper: 30 s at 8 deg/s (three 10 s periods) and
  # 20 s at the other speeds (10 to 30 periods). Speeds run in the written order.
  # Per speed: no control first, then static and dynamic in a shuffled order,
  # three trials each (blocked); dynamic without the LPV filter at the end of the
  # 8 deg/s trials.
  - id: tracking
    kind: assisted_tracking
    amplitude_deg: 20
    speeds:
      - {speed_dps: 8, duration_s: 30, extra_conditions: [dynamic_nolpv]}
      - {speed_dps: 40, duration_s: 20}
      - {speed_dps: 80, duration_s: 20}
      - {speed_dps: 120, duration_s: 20}
    conditions: [none, static, dynamic]
    trials_per_condition: 3
    condition_order:
      mode: shuffled
      first: [none]
      last: [dynamic_nolpv]
      repetitions: blocked
    speed_order: {mode: fixed}
    rest_between_s: 10         # not in the paper

  - id: reachintro
    kind: instruction
    title: Target reaching
    text: >-
      Move your wrist to each target at a speed you are comfortable with and
      hold it there until the next target appears.

  # +/-20, +/-10 and 0 deg, each three times: 15 targets per trial, drawn per
  # trial in rounds (every target once per round, no target twice in a row).
  # A target advances after 0.5 s within 2.5 deg; timeout_s is our choice.
  - id: reaching
    kind: target_reaching
    targets_deg: [-20, -10, 0, 10, 20]
    repeats: 3
    tolerance_deg: 2.5
    dwell_s: 0.5
    timeout_s: 15
    target_order: {mode: shuffled, repetitions: interleaved}
    conditions: [none, static, dynamic]
    trials_per_condition: 3
    condition_order: {mode: shuffled, first: [none], repetitions: blocked}
    rest_between_s: 10         # not in the paper
