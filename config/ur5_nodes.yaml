# Node parameters for the UR5 (ros2 run ikt_ros <node> --ros-args --params-file FILE;
# also read by `ikt replay --params`). Values of a float parameter need a decimal point.
/**:
  ros__parameters:
    diagnostics_period_s: 1.0

feature_extractor:
  ros__parameters:
    robot_profile: ur5                # config/ur5.yaml: topics, joints, feature settings
    features_topic: /ikt/trial_features
    modalities: audio,effort,force
    reorder_window_s: 0.5             # how far out of stamp order sensor messages may arrive
    max_gap_s: 0.1
    advance_period_s: 0.1
    sensor_queue_depth: 50            # 125 Hz joint states: 0.4 s of slack per topic
    # volatile matches volatile publishers (audio_common's audio_capture publishes AudioInfo
    # reliable + volatile, re-sent every 5 s) and transient-local ones (bag_replay);
    # transient_local would match only the latter. See docs/nodes.md, "Connecting to your robot".
    audio_info_durability: volatile
    events_durability: volatile
    audio_info_timeout_s: 3.0         # WARN on /diagnostics when audio comes without AudioInfo
    end_of_stream_topic: /ikt/end_of_stream
    time_jump_s: 5.0

transfer_node:
  ros__parameters:
    bundle_path: ""                   # set with the launch argument bundle:=... or ros2 param set
    confidence_threshold: 0.5
    features_topic: /ikt/trial_features
    predictions_topic: /ikt/predictions
    service_name: predict_properties
    cache_size: 256
    beliefs_topic: /ikt/object_beliefs  # one ObjectBelief per trial per object session
    max_sessions: 64                  # object sessions open at once (the least recent closes)
    session_idle_timeout_s: 300.0     # sensor seconds without a trial before a session closes
    exploration_policy: ""            # "": the bundle's plan; or fixed, learned, active
    stop_confidence: 0.0              # 0: the bundle's learned stop; else settle at this posterior

bag_replay:
  ros__parameters:
    bag_path: ""
    rate: 1.0
    loop: false
    topics: ""                        # empty: every topic of the bag
    publish_clock: true
    tick_s: 0.01
    step_s: 0.05
    tail_s: 1.0
    exit_on_end: true
    start_delay_s: 0.0
    wait_for_subscribers: false       # the replay launch file turns it on (wait:=true)
    wait_topics: ""                   # empty: every played topic
    wait_timeout_s: 30.0
    end_of_stream_topic: /ikt/end_of_stream
