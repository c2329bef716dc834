# Robot profile: Universal Robots UR5 with a Robotiq 85 gripper (the paper's second robot).
robot: ur5
topics:
  joint_states: /joint_states
  wrench: /wrench
  audio: /audio/audio_stamped
  audio_info: /audio/audio_info
  events: /ikt/behavior_events
rates_hz:
  joint_states: 125.0
  wrench: 125.0
  audio: 16000.0
max_trial_s: 30.0
features:
  joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
           wrist_1_joint, wrist_2_joint, wrist_3_joint]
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
