# ROS 2 Jazzy: build both packages with colcon and run the test suite through colcon test.
# The everyday CI (.ci/run) runs without ROS; this job checks the ROS side: ikt_ros_msgs
# generates, the nodes install, and the tests also pass with rclpy importable.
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
          # -r: keep going if a key (e.g. audio_common_msgs) has no binary for this platform;
          # only the nodes need it at run time, the build and the tests do not.
          rosdep install --from-paths . msg_schemas --ignore-src --rosdistro jazzy -y -r

      - name: Python dependencies not packaged for Ubuntu (pip)
        run: |
          python3 -m pip install --break-system-packages \
            --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
          python3 -m pip install --break-system-packages -c constraints.txt \
            librosa rosbags mcap safetensors "scikit-learn>=1.4,<1.11" hypothesis

      - name: colcon build
        run: |
          source /opt/ros/jazzy/setup.bash
          colcon build --base-paths . msg_schemas --event-handlers console_direct+

      - name: colcon test
        run: |
          source /opt/ros/jazzy/setup.bash
          source install/setup.bash
          colcon test --base-paths . msg_schemas --event-handlers console_direct+ \
            --pytest-args -q
          colcon test-result --verbose
