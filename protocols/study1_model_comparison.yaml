# Study 1: inverse-plant model evaluation (paper Section IV-A).
#
# Per participant: per-user pressure range, calibration without the springs
# (Section IV-A: "we did not include the springs in the test rig"), then the six
# identified models S1-S3 (static) and D1-D3 (Hammerstein) used open-loop as
# feedforward controllers on 20 deg sinusoids at 0.1 Hz (30 s, three cycles),
# 1.0 Hz and 2.0 Hz (10 s each). The participant stays relaxed throughout.
# Study 1 records no EMG, so there is no `emg` section and no MVC block.
study_id: study1_model_comparison
version: "1.0"
description: >-
  Accuracy of six inverse-plant models (S1-S3 static, D1-D3 dynamic) as
  open-loop feedforward controllers on 0.1, 1.0 and 2.0 Hz sinusoids of 20 deg,
  small pouch actuator, no springs (Section IV-A).

rig:
  driver: simulated            # `serial` on the real rig
  loop_rate_hz: 100            # Section III-A: control loop at 100 Hz
  display_rate_hz: 30          # GUI at 30 Hz
  actuator: small_pouch        # Section IV-B: "used the small pouch geometry"
  springs: false
  hardware_max_pressure_kpa: 200   # Festo VEAB-L-26-D9: 0-2 bar

# Feedforward trials apply no assistance (alpha is not used); S3 and D3 invert their
# Preisach map through the swapped Everett surface, the paper's method (Section III-C).
controller:
  s3_inverse: swap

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
      hand support. Keep the wrist relaxed for the whole session: the device
      moves your wrist, you do not need to help it.

  - id: range
    kind: pressure_range
    title: Per-user pressure range
    ceiling_kpa: 150           # not in the paper; below the 200 kPa regulator limit
    ramp_rate_kpa_s: 10
    target_angle_deg: 30       # beyond the 20 deg tracking amplitude

  - id: relax
    kind: instruction
    title: Calibration
    text: Stay relaxed while we collect the calibration data (about 2.5 minutes).

  # Section III-B: four concentric loops (major + three minor) of 20 s each,
  # then a 60 s logarithmic chirp up to 10 Hz: 140 s.
  - id: calib
    kind: calibration
    loops: 4
    loop_period_s: 20
    chirp_start_hz: 0.1
    chirp_end_hz: 10
    chirp_duration_s: 60

  - id: ffintro
    kind: instruction
    title: Feedforward tracking
    text: >-
      The device will now move your wrist along different paths. Stay relaxed
      and do not resist or help the motion.

  # "We pseudo-randomized the order of the different models and frequencies."
  # We read this as one shuffled order over all 18 (frequency, model) trials
  # (mix_frequencies: true with a shuffled model_order), so neither the
  # frequency nor the model is confounded with time on the rig. The other
  # reading, frequency blocks in a shuffled order with the models shuffled
  # inside each block, is mix_frequencies: false with frequency_order and
  # model_order both {mode: shuffled}.
  - id: feedforward
    kind: feedforward_tracking
    amplitude_deg: 20
    frequencies:
      - {frequency_hz: 0.1, duration_s: 30}   # three full cycles
      - {frequency_hz: 1.0, duration_s: 10}
      - {frequency_hz: 2.0, duration_s: 10}
    models: [S1, S2, S3, D1, D2, D3]
    trials_per_model: 1
    mix_frequencies: true
    model_order: {mode: shuffled}
    rest_between_s: 5          # not in the paper: lets the wrist settle between trials
