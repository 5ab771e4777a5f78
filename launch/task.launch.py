"""Launch simulator, readout and task node for a pattern task in a ROS 2 install.

    ros2 launch origami_rc_ros task.launch.py task:=van_der_pol

The parameters are built by origami_rc_ros.bringup.launch_parameters, the module that
`origami-rc bringup` and config/<task>.yaml use, so the three cannot drift; an unknown task
is refused with the list of tasks before any node starts.  Stability needs a weights file:
write its parameters with `origami-rc bringup stability --weights W.npz --write-config P.yaml`
and pass them yourself.  The task node ends the run after its final score and shuts the
launch down.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node

from origami_rc_ros.bringup import launch_parameters
from origami_rc_ros.reservoir.registry import task_names


def _nodes(context):
    # raises ParameterError ("task = 'foo' is invalid: allowed one of ...") for an unknown task
    params = launch_parameters(context.launch_configurations['task'], 'task.launch.py')
    nodes = {name: Node(package='origami_rc_ros', executable=name, name=name,
                        parameters=[params[name]['ros__parameters']], output='screen')
             for name in ('simulator', 'readout', 'task')}
    stop_when_scored = RegisterEventHandler(OnProcessExit(
        target_action=nodes['task'], on_exit=[EmitEvent(event=Shutdown(reason='task scored'))]))
    return [*nodes.values(), stop_when_scored]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('task', default_value='van_der_pol',
                              description=' | '.join(task_names(launch_file='task.launch.py'))),
        OpaqueFunction(function=_nodes),
    ])
