"""Lockstep closed loop over DDS (issue 4): simulator and readout nodes as processes.

    python bench/bench_lockstep.py [--size 9] [--seconds 20] [--out docs/bench_lockstep.json]

The readout runs the closed loop from weights trained in process (quick quadratic task); a
probe node in this process only listens to joint_states and records the wall-clock arrival of
every sample: the time between two samples is one full round trip (simulator step, publish,
readout, command, next step). Reports steps per second and the median / p99 round trip.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'origami_rc_ros'))

import numpy as np  # noqa: E402

from origami_rc_ros.nodes.bringup import node_parameters, ros_env, stop, write_parameters  # noqa: E402
from origami_rc_ros.reservoir.tasks import default_settings, pattern_generation  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=20.0, help='wall seconds measured')
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_lockstep_'))
    trained = pattern_generation('quadratic', settings=default_settings('quadratic', quick=True))
    weights = trained.readout.save(tmp / 'w.npz')
    params = node_parameters('quadratic', quick=True)
    params['simulator']['ros__parameters'].update({'max_steps': 0, 'marker_period': 0.0})
    params['readout']['ros__parameters'].update({'weights_file': str(weights), 'use_teacher': False})
    pfile = write_parameters(tmp / 'p.yaml', params)
    domain = 150 + os.getpid() % 80
    env = ros_env(domain)
    procs = {n: subprocess.Popen([sys.executable, '-m', f'origami_rc_ros.nodes.{n}', '--ros-args',
                                  '--params-file', str(pfile)], env=env, cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for n in ('simulator', 'readout')}
    os.environ.update({'ROS_DOMAIN_ID': str(domain), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    import rclpy
    from sensor_msgs.msg import JointState
    from origami_rc_ros.nodes.common import QOS_LOCKSTEP, TOPICS
    arrivals: list[float] = []
    rclpy.init()
    try:
        node = rclpy.create_node('bench_probe')
        node.create_subscription(JointState, TOPICS['joint_states'],
                                 lambda m: arrivals.append(time.perf_counter()), QOS_LOCKSTEP)
        t_end = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if arrivals and t_end is None:
                t_end = time.monotonic() + 2.0 + args.seconds     # 2 s warm-up
            if t_end is not None and time.monotonic() > t_end:
                break
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop(procs)
    a = np.array(arrivals)
    a = a[a > a[0] + 2.0]
    dt = np.diff(a)
    out = {'command': 'python bench/bench_lockstep.py', 'sheet': '9x9', 'sensors': 112,
           'commanded_creases': len(params['simulator']['ros__parameters']['command_joints']),
           'steps_measured': int(len(dt)), 'steps_per_s': float(len(dt) / (a[-1] - a[0])),
           'round_trip_median_ms': float(np.median(dt) * 1e3),
           'round_trip_p99_ms': float(np.percentile(dt, 99) * 1e3),
           'round_trip_max_ms': float(dt.max() * 1e3)}
    print(json.dumps(out, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
