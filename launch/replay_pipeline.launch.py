"""Replay pipeline: bag_replay + feature_extractor + transfer_node on the bag's clock.

    ros2 launch ikt_ros replay_pipeline.launch.py bag:=run1/ robot:=ur5 bundle:=/path/to/bundle

bag_replay publishes the bag's topics and ``/clock``; the other two run with ``use_sim_time``.
When the bag has been played (and ``loop`` is false) bag_replay exits and the launch shuts down.
Arguments: those of live_pipeline.launch.py plus ``bag``, ``rate`` (1.0; 0 = as fast as
possible) and ``loop`` (false).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def default_params_file(robot):
    """The installed config/<robot>_nodes.yaml, or '' when there is none."""
    name = os.path.splitext(os.path.basename(robot))[0]
    path = os.path.join(get_package_share_directory('ikt_ros'), 'config', f'{name}_nodes.yaml')
    return path if os.path.isfile(path) else ''


def _launch(context):
    robot = LaunchConfiguration('robot').perform(context)
    bundle = LaunchConfiguration('bundle').perform(context)
    params_file = LaunchConfiguration('params_file').perform(context) or default_params_file(robot)
    files = [params_file] if params_file else []
    extractor = {'robot_profile': robot, 'use_sim_time': True}
    transfer = {'use_sim_time': True}
    if bundle:
        transfer['bundle_path'] = bundle
    replay = {
        'bag_path': LaunchConfiguration('bag').perform(context),
        'rate': float(LaunchConfiguration('rate').perform(context)),
        'loop': LaunchConfiguration('loop').perform(context).lower() in ('true', '1', 'yes'),
        'use_sim_time': False,
    }
    player = Node(package='ikt_ros', executable='bag_replay', name='bag_replay',
                  parameters=[*files, replay], output='screen')
    return [
        Node(package='ikt_ros', executable='feature_extractor', name='feature_extractor',
             parameters=[*files, extractor], output='screen'),
        Node(package='ikt_ros', executable='transfer_node', name='transfer_node',
             parameters=[*files, transfer], output='screen'),
        player,
        RegisterEventHandler(OnProcessExit(
            target_action=player,
            on_exit=[EmitEvent(event=Shutdown(reason='bag_replay finished'))])),
    ]


def generate_launch_description():
    """Launch description of the replay pipeline."""
    return LaunchDescription([
        DeclareLaunchArgument('bag', description='bag to play (rosbag2 folder, .mcap, .db3)'),
        DeclareLaunchArgument('robot', default_value='ur5',
                              description='robot profile: ur5, baxter or a YAML path'),
        DeclareLaunchArgument('bundle', default_value='',
                              description='model bundle folder (ikt train)'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='parameters file (default config/<robot>_nodes.yaml)'),
        DeclareLaunchArgument('rate', default_value='1.0',
                              description='playback rate; 0 = as fast as possible'),
        DeclareLaunchArgument('loop', default_value='false', description='play the bag again'),
        OpaqueFunction(function=_launch),
    ])
