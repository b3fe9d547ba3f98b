# Study 1, second session: the large pouch (paper Section IV-B, Fig. 5b).
#
# "To see how our modeling strategy adapted to soft exosuits with different air
# flow dynamics, we evaluated the large pouch geometry using the 1.0 Hz reference
# trajectory (see Fig. 5b). We selected models S3 and D3 for this experiment."
# The same participants as protocols/study1_model_comparison.yaml (the small-pouch
# session) come back with the large pouch fitted (Section III-A: pouches 25 %
# larger, 37.5 x 15 mm against 30 x 12 mm). The models describe the person with
# the actuator they wear, so this session repeats the per-user pressure range and
# the 140 s calibration (Section III-B) before the feedforward trials; the
# participant stays relaxed throughout, no springs, no EMG.
#
# study_id is the small-pouch session's: both sessions are one study, which the
# analysis splits by the recorded actuator (Fig. 5b, condition_summary.csv and the
# paired S3-D3 tests per pouch). The simulated participant of a dry run is drawn
# from the participant id and the population seed only, so sub-P01 is the same
# simulated person in both sessions; only the pouch differs.
study_id: study1_model_comparison
version: "1.0"
description: >-
  Large-pouch session of study 1: the static (S3) and dynamic (D3) inverse-plant
  models as open-loop feedforward controllers on a 1.0 Hz sinusoid of 20 deg,
  large pouch actuator, no springs (Section IV-B, Fig. 5b).

rig:
  driver: simulated            # `serial` on the real rig
  loop_rate_hz: 100            # Section III-A: control loop at 100 Hz
  display_rate_hz: 30          # GUI at 30 Hz
  actuator: large_pouch        # Section IV-B: "we evaluated the large pouch geometry" (Fig. 5b)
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

  # Section IV-B: S3 and D3 at 1.0 Hz, 10 s each ("For the 1.0 Hz and 2.0 Hz
  # trajectories, we collected 10 seconds of data"), one trial per model as in
  # the small-pouch session, in a pseudo-random order per participant (Section
  # IV-A: "We pseudo-randomized the order of the different models").
  - id: feedforward
    kind: feedforward_tracking
    amplitude_deg: 20
    frequencies:
      - {frequency_hz: 1.0, duration_s: 10}
    models: [S3, D3]
    trials_per_model: 1
    model_order: {mode: shuffled}
    rest_between_s: 5          # not in the paper: lets the wrist settle between trials
