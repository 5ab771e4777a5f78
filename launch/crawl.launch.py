"""Launch the crawler's training run in a ROS 2 install: simulator (robot = crawler), readout,
task and gait node.

    ros2 launch origami_rc_ros crawl.launch.py

Parameters come from config/crawl_training.yaml (written by `origami-rc bringup crawl_training
--write-config`); the solved readout goes where the readout's weights_out says (set it, e.g.
with a parameter file of your own).  The gait from total rest needs those weights: write its
parameters per run with `origami-rc bringup crawl --weights W.npz --write-config P.yaml` and
start the four executables with `--ros-args --params-file P.yaml`.  The task node ends the run
after its final score and shuts the launch down.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node


def generate_launch_description():
    params = os.path.join(get_package_share_directory('origami_rc_ros'), 'config',
                          'crawl_training.yaml')
    nodes = [Node(package='origami_rc_ros', executable=exe, name=exe, parameters=[params],
                  output='screen') for exe in ('simulator', 'readout', 'task', 'gait')]
    stop_when_scored = RegisterEventHandler(OnProcessExit(
        target_action=nodes[2], on_exit=[EmitEvent(event=Shutdown(reason='task scored'))]))
    return LaunchDescription(nodes + [stop_when_scored])
