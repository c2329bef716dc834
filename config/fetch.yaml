# Robot profile: a Fetch-like mobile manipulator (the simulator's third robot, docs/simulator.md):
# 7-DoF arm on a mobile base, a 6-axis force-torque sensor at the wrist, joint effort only as a
# low-rate (25 Hz, held) noisy estimate from motor currents, a microphone on the head.
robot: fetch
topics:
  joint_states: /joint_states
  wrench: /wrist_ft/wrench
  audio: /head_mic/audio_stamped
  audio_info: /head_mic/audio_info
  events: /ikt/behavior_events
rates_hz:
  joint_states: 100.0
  wrench: 100.0
  audio: 16000.0
max_trial_s: 30.0
features:
  joints: [shoulder_pan_joint, shoulder_lift_joint, upperarm_roll_joint, elbow_flex_joint,
           forearm_roll_joint, wrist_flex_joint, wrist_roll_joint]
  audio:
    sample_rate_hz: 16000
    n_fft: 1024
    hop_length: 512
    n_mels: 60
    n_time_bins: 10
    n_freq_bins: 10
    top_db: 80.0
  haptic:
    n_time_bins: 10
  force_axes: [x, y, z]
