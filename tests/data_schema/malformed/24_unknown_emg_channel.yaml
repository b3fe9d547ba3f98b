# expect: emg.channels.1 | unknown EMG channel(s) ['FCX']
study_id: t
version: "1"
emg:
  channels: [FCU, FCX]   #< FCX
blocks:
  - {id: r, kind: rest, duration_s: 5}
