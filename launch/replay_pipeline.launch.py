"""Replay pipeline: bag_replay + feature_extractor + transfer_node on the bag's clock.

    ros2 launch ikt_ros replay_pipeline.launch.py bag:=run1/ robot:=ur5 bundle:=/path/to/bundle

bag_replay publishes the bag's topics and ``/clock``; the other two run with ``use_sim_time``.
bag_replay waits (``wait:=true``, the default) until the extractor subscribes to the robot
profile's topics, the end-of-stream marker and ``/clock`` and the transfer node to
``/ikt/trial_features`` (it takes seconds to import torch and load its bundle), for at most
``wait_timeout`` s, then ``start_delay`` s more, so that no volatile sensor message is published
before discovery. When the bag has been played (and ``loop`` is false) bag_replay sends its
end-of-stream marker (the extractor flushes its last trial), exits, and the launch shuts down.
If bag_replay fails (a missing or damaged bag, nobody subscribing) the launch logs the exit code
and ends with a non-zero status: ``ros2 launch`` returns 1 only when an action or event handler
raises (launch/launch/launch_service.py, jazzy: ``run_async``), so the exit handler raises.
Arguments: those of live_pipeline.launch.py plus ``bag``, ``rate`` (1.0; 0 = as fast as
possible), ``loop`` (false), ``wait`` (true), ``wait_timeout`` (60.0) and ``start_delay``
(0.5).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def default_params_file(robot):
    """The installed config/<robot>_nodes.yaml, or '' when there is none."""
    name = os.path.splitext(os.path.basename(robot))[0]
    path = os.path.join(get_package_share_directory('ikt_ros'), 'config', f'{name}_nodes.yaml')
    return path if os.path.isfile(path) else ''


FEATURES_TOPIC = '/ikt/trial_features'
END_OF_STREAM_TOPIC = '/ikt/end_of_stream'


def wait_topics(robot):
    """The topics bag_replay waits for: what the extractor and the transfer node subscribe."""
    from ikt_ros.config import load_profile

    topics = load_profile(robot).topics
    names = [topics.joint_states, topics.wrench, topics.audio, topics.audio_info, topics.events,
             END_OF_STREAM_TOPIC, FEATURES_TOPIC, '/clock']
    return ','.join(t for t in names if t)


def on_player_exit(event, context):
    """bag_replay ended: shut down; if it failed, say so and make ros2 launch exit non-zero."""
    code = event.returncode
    if code == 0:
        return [EmitEvent(event=Shutdown(reason='bag_replay finished'))]
    # A raised exception is what makes LaunchService.run() return 1 (and shuts the launch down).
    raise RuntimeError(f'bag_replay failed with exit code {code} (see its error above)')


def _truthy(text):
    return text.lower() in ('true', '1', 'yes')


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
        'loop': _truthy(LaunchConfiguration('loop').perform(context)),
        'use_sim_time': False,
        'wait_for_subscribers': _truthy(LaunchConfiguration('wait').perform(context)),
        'wait_topics': wait_topics(robot),
        'wait_timeout_s': float(LaunchConfiguration('wait_timeout').perform(context)),
        'start_delay_s': float(LaunchConfiguration('start_delay').perform(context)),
        'end_of_stream_topic': END_OF_STREAM_TOPIC,
    }
    player = Node(package='ikt_ros', executable='bag_replay', name='bag_replay',
                  parameters=[*files, replay], output='screen')
    return [
        Node(package='ikt_ros', executable='feature_extractor', name='feature_extractor',
             parameters=[*files, extractor], output='screen'),
        Node(package='ikt_ros', executable='transfer_node', name='transfer_node',
             parameters=[*files, transfer], output='screen'),
        player,
        LogInfo(msg=f'bag_replay waits for subscribers on {replay["wait_topics"]}'
                if replay['wait_for_subscribers'] else 'bag_replay starts without waiting'),
        RegisterEventHandler(OnProcessExit(target_action=player, on_exit=on_player_exit)),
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
        DeclareLaunchArgument('wait', default_value='true',
                              description='wait until the pipeline subscribes before playing'),
        DeclareLaunchArgument('wait_timeout', default_value='60.0',
                              description='fail when nothing subscribed within this many s'),
        DeclareLaunchArgument('start_delay', default_value='0.5',
                              description='seconds to wait more once matched'),
        OpaqueFunction(function=_launch),
    ])
