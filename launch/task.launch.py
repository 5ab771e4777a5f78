"""Launch simulator, readout and task node for a pattern task in a ROS 2 install.

    ros2 launch origami_rc_ros task.launch.py task:=van_der_pol

Parameters come from config/<task>.yaml (written by `origami-rc bringup TASK --write-config`;
stability needs a weights file: write its parameters with --weights and pass them yourself);
the task node ends the run after its final score and shuts the launch down.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node


def _nodes(context):
    task = context.launch_configurations['task']
    params = os.path.join(get_package_share_directory('origami_rc_ros'), 'config', f'{task}.yaml')
    sim = Node(package='origami_rc_ros', executable='simulator', name='simulator',
               parameters=[params], output='screen')
    readout = Node(package='origami_rc_ros', executable='readout', name='readout',
                   parameters=[params], output='screen')
    task_node = Node(package='origami_rc_ros', executable='task', name='task',
                     parameters=[params], output='screen')
    stop_when_scored = RegisterEventHandler(OnProcessExit(
        target_action=task_node, on_exit=[EmitEvent(event=Shutdown(reason='task scored'))]))
    return [sim, readout, task_node, stop_when_scored]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('task', default_value='van_der_pol',
                              description='quadratic | van_der_pol | lissajous | modulation | '
                                          'emulation | failure_recovery'),
        OpaqueFunction(function=_nodes),
    ])
