"""Live pipeline: feature_extractor + transfer_node on the robot's own topics.

    ros2 launch ikt_ros live_pipeline.launch.py robot:=ur5 bundle:=/path/to/bundle

Arguments: ``robot`` (profile name or YAML path, default ur5), ``bundle`` (model bundle folder;
empty: the params file's ``bundle_path``), ``params_file`` (default: the installed
``config/<robot>_nodes.yaml`` when it exists).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def default_params_file(robot):
    """The installed config/<robot>_nodes.yaml, or '' when there is none."""
    name = os.path.splitext(os.path.basename(robot))[0]
    path = os.path.join(get_package_share_directory('ikt_ros'), 'config', f'{name}_nodes.yaml')
    return path if os.path.isfile(path) else ''


def pipeline_nodes(robot, bundle, params_file, use_sim_time):
    """The feature_extractor and transfer_node actions."""
    files = [params_file] if params_file else []
    extractor = {'robot_profile': robot, 'use_sim_time': use_sim_time}
    transfer = {'use_sim_time': use_sim_time}
    if bundle:
        transfer['bundle_path'] = bundle
    return [
        Node(package='ikt_ros', executable='feature_extractor', name='feature_extractor',
             parameters=[*files, extractor], output='screen'),
        Node(package='ikt_ros', executable='transfer_node', name='transfer_node',
             parameters=[*files, transfer], output='screen'),
    ]


def _launch(context):
    robot = LaunchConfiguration('robot').perform(context)
    bundle = LaunchConfiguration('bundle').perform(context)
    params_file = LaunchConfiguration('params_file').perform(context) or default_params_file(robot)
    return pipeline_nodes(robot, bundle, params_file, use_sim_time=False)


def generate_launch_description():
    """Launch description of the live pipeline."""
    return LaunchDescription([
        DeclareLaunchArgument('robot', default_value='ur5',
                              description='robot profile: ur5, baxter or a YAML path'),
        DeclareLaunchArgument('bundle', default_value='',
                              description='model bundle folder (ikt train)'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='parameters file (default config/<robot>_nodes.yaml)'),
        OpaqueFunction(function=_launch),
    ])
