# ROS 2 Jazzy: build both packages with colcon and run the test suite through colcon test.
# The everyday CI (.ci/run) runs without ROS; this job checks the ROS side: ikt_ros_msgs
# generates, the nodes install, the tests also pass with rclpy importable, and
# test/test_rclpy_integration.py runs bag_replay -> feature_extractor -> transfer_node under real
# rclpy (IKT_ROS_REQUIRE_RCLPY=1: it fails, rather than skips, if rclpy or ikt_ros_msgs is
# missing). The job fails when any test fails.
name: ros2

on:
  push:
  pull_request:

jobs:
  jazzy:
    runs-on: ubuntu-24.04
    container: ros:jazzy
    timeout-minutes: 60
    defaults:
      run:
        shell: bash
    steps:
      - uses: actions/checkout@v4

      - name: System dependencies (rosdep)
        run: |
          apt-get update
          rosdep update --rosdistro jazzy
          # No -r: every key must resolve (audio_common_msgs is released for Jazzy); an
          # unresolved one fails the job instead of being skipped quietly.
          rosdep install --from-paths . msg_schemas --ignore-src --rosdistro jazzy -y

      - name: Python dependencies not packaged for Ubuntu (pip)
        run: |
          python3 -m pip install --break-system-packages \
            --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
          python3 -m pip install --break-system-packages -c constraints.txt \
            librosa soundfile rosbags mcap safetensors "scikit-learn>=1.4,<1.11" hypothesis

      - name: colcon build
        run: |
          source /opt/ros/jazzy/setup.bash
          colcon build --base-paths . msg_schemas --event-handlers console_direct+

      - name: colcon test
        run: |
          source /opt/ros/jazzy/setup.bash
          source install/setup.bash
          export IKT_ROS_REQUIRE_RCLPY=1
          colcon test --base-paths . msg_schemas --event-handlers console_direct+ \
            --return-code-on-test-failure --pytest-args -q -ra
          colcon test-result --verbose
