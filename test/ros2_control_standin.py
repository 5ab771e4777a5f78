"""A stand-in for a real origami sheet behind ros2_control (test helper, run as a process).

Two nodes in one process, as a controller_manager hosts its controllers:
``joint_state_broadcaster`` publishes ``/joint_states`` and ``crease_position_controller`` (a
forward_command_controller) takes ``~/commands``, both with rclcpp::SystemDefaultsQoS as the
real ones.  Like a broadcaster it names every joint of the robot (all creases, in a shuffled
order, and a joint that is not a crease), fills position, velocity and effort, and stamps with
the wall clock.  Behind them the sheet of the design file: the first sample is after one step
at the design rest angles (the sheet at rest); each command sets the commanded creases' rest
angles and steps once, then the next sample goes out.  After N samples it saves every fold
angle it measured to OUT (.npz) and exits.

    python ros2_control_standin.py DESIGN_YAML WEIGHTS_NPZ N OUT
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from rclpy.qos import qos_profile_system_default
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from origami_rc_ros.config import load_config
from origami_rc_ros.plants import SheetPlant
from origami_rc_ros.reservoir.readout import Readout


def main() -> int:
    design_file, weights_file, n, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    cfg = load_config(design_file)
    layout = Readout.load(weights_file).layout
    command_ids = np.array(list(layout['input_ids']) + list(layout['feedback_ids']),
                           dtype=np.int64)
    plant = SheetPlant(cfg, cfg.simulation.dt)
    plant.prepare(command_ids)
    n_creases = plant.sheet.n_creases
    order = np.random.default_rng(7).permutation(n_creases)
    names = [f'crease_{k:03d}' for k in order] + ['tail_joint']
    rclpy.init()
    broadcaster = rclpy.create_node('joint_state_broadcaster')
    controller = rclpy.create_node('crease_position_controller')
    pub = broadcaster.create_publisher(JointState, 'joint_states', qos_profile_system_default)
    phis: list[np.ndarray] = []
    commands: list[np.ndarray] = []

    def publish(phi: np.ndarray, rate: np.ndarray) -> None:
        msg = JointState()
        msg.header.stamp = broadcaster.get_clock().now().to_msg()
        msg.name = names
        msg.position = phi[order].tolist() + [0.0]
        msg.velocity = rate[order].tolist() + [0.0]
        msg.effort = [0.0] * len(names)
        pub.publish(msg)
        phis.append(phi[:n_creases].copy())

    def on_command(msg: Float64MultiArray) -> None:
        if len(phis) >= n:
            return
        data = np.asarray(msg.data, dtype=float)
        if data.shape != command_ids.shape:
            raise SystemExit(f'command of {data.size} values, expected {command_ids.size}')
        commands.append(data)
        plant.model.rest_angles[command_ids] = data
        publish(*plant.step())

    controller.create_subscription(Float64MultiArray, '~/commands', on_command,
                                   qos_profile_system_default)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(broadcaster)
    executor.add_node(controller)
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() == 0:         # the readout discovered
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise SystemExit('no joint_states subscriber within 60 s')
    print('standin: readout matched', flush=True)
    publish(*plant.step())                           # the sheet at rest
    deadline = time.monotonic() + 120
    while len(phis) < n and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    np.savez(out, phi=np.array(phis), commands=np.array(commands))
    print(f'standin: {len(phis)} samples, {len(commands)} commands', flush=True)
    rclpy.try_shutdown()
    return 0 if len(phis) >= n else 1


if __name__ == '__main__':
    raise SystemExit(main())
