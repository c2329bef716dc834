# Robot profile: Rethink Baxter, left arm, 2-finger gripper (the paper's first robot).
robot: baxter
topics:
  joint_states: /robot/joint_states
  wrench: /robot/limb/left/endpoint_wrench
  audio: /audio/audio_stamped
  audio_info: /audio/audio_info
  events: /ikt/behavior_events
rates_hz:
  joint_states: 100.0
  wrench: 100.0
  audio: 16000.0
max_trial_s: 30.0
features:
  joints: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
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
