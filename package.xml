<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ikt_ros</name>
  <version>0.1.0</version>
  <description>
    Cross-robot transfer of implicit knowledge of non-visual object properties (weight, contents,
    identity) from joint effort, wrench and audio: feature extraction, EDN and KEMA projections,
    property recognition, and ROS 2 nodes with offline bag replay.
  </description>
  <maintainer email="maintainers@ikt-ros.invalid">ikt_ros maintainers</maintainer>
  <license>MIT</license>

  <!-- Everything the nodes, the rclpy glue and the launch files import or look up by name
       (test/test_ros_reality.py checks this list against the sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosidl_runtime_py</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ikt_ros_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>audio_common_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-joblib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-soundfile</exec_depend>
  <!-- Not in rosdep's base keys; installed from PyPI (see README): torch, librosa, rosbags, mcap, safetensors. -->
  <exec_depend>python3-pip</exec_depend>

  <!-- The tests are pytest modules; test/test_rclpy_integration.py runs the nodes under rclpy. -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
