"""Launch the crawler's training run in a ROS 2 install: simulator (robot = crawler), readout,
task and gait node.

    ros2 launch origami_rc_ros crawl.launch.py

The parameters are built by origami_rc_ros.bringup.launch_parameters('crawl_training'), the
module that `origami-rc bringup crawl_training` and config/crawl_training.yaml use; the solved
readout goes where the readout's weights_out says (set it, e.g. with a parameter file of your
own).  The gait from total rest needs those weights: write its parameters per run with
`origami-rc bringup crawl --weights W.npz --write-config P.yaml` and start the four
executables with `--ros-args --params-file P.yaml`.  The task node ends the run after its
final score and shuts the launch down.
"""

from launch import LaunchDescription
from launch.actions import EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node

from origami_rc_ros.bringup import launch_parameters


def generate_launch_description():
    params = launch_parameters('crawl_training', 'crawl.launch.py')
    nodes = [Node(package='origami_rc_ros', executable=exe, name=exe,
                  parameters=[params[exe]['ros__parameters']], output='screen')
             for exe in ('simulator', 'readout', 'task', 'gait')]
    stop_when_scored = RegisterEventHandler(OnProcessExit(
        target_action=nodes[2], on_exit=[EmitEvent(event=Shutdown(reason='task scored'))]))
    return LaunchDescription(nodes + [stop_when_scored])
