"""Lockstep closed loop over DDS (issue 4): simulator and readout nodes as processes.

    python bench/bench_lockstep.py [--seconds 20] [--rounds 2] [--out docs/bench_lockstep.json]
    python bench/bench_lockstep.py --ref REV [--rounds 4] [--out docs/bench_message_path.json]
    python bench/bench_lockstep.py --transports [--rounds 3] [--out docs/bench_transports.json]

``--ref REV``: plain runs only, alternating the nodes of this tree with those of commit REV
(checked out by ``git worktree`` and put first on the nodes' PYTHONPATH), so both see the same
machine load; reports the rate ratio (the message path's speed-up).
``--transports``: plain runs alternating the DDS set-ups of the nodes (docs/NODES.md,
"Isolation"): ROS 2's LOCALHOST discovery range (shared memory and UDP on every interface,
the set-up before the loopback profile), the shipped loopback profile (shared memory and UDP
on 127.0.0.1) and the same without shared memory (UDP on 127.0.0.1 only).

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
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from origami_rc_ros.bringup import node_parameters, ros_env, stop, write_parameters  # noqa: E402
from origami_rc_ros.reservoir.tasks import pattern_generation  # noqa: E402
from origami_rc_ros.reservoir.registry import default_settings  # noqa: E402


# a do-nothing raw subscriber of the same topics with the same QoS and priority as the
# recorder: separates the cost of one more DDS reader from the cost of writing the bag
LISTENER = """
import os, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from origami_rc_ros.nodes.recorder import RECORDABLE, RECORDER_QUEUE, lower_priority
lower_priority()
rclpy.init()
n = rclpy.create_node('bench_listener')
for topic, (_, cls, q) in RECORDABLE.items():
    n.create_subscription(cls, topic, lambda data: None, QoSProfile(history=q.history,
        depth=RECORDER_QUEUE, reliability=q.reliability, durability=q.durability), raw=True)
ex = EventsExecutor(); ex.add_node(n)
try:
    while rclpy.ok():          # spun as the recorder spins
        ex.spin_once(timeout_sec=0.1)
except BaseException:
    pass
"""


def measure(tmp: Path, pfile: Path, seconds: float, mode: str, run: int,
            bag_dir: Path | None = None, pythonpath: str | None = None,
            env_extra: dict | None = None, compression: str | None = None) -> dict:
    """One lockstep run of simulator and readout; ``mode`` 'recording' adds a recorder of every
    project topic, 'listener' a subscriber of the same topics that does nothing; a probe
    times the arrival of every sample."""
    record = mode == 'recording'
    bag = (bag_dir or tmp) / f'bag{run}'

    domain = 150 + (os.getpid() + run) % 80
    env = ros_env(domain)
    if pythonpath:
        env['PYTHONPATH'] = pythonpath
    if env_extra:
        env = _with(env, env_extra)
    names = ['simulator', 'readout']
    extra = {}
    if record:
        names.insert(0, 'recorder')
        extra['recorder'] = ['-p', f'path:={bag}'] + (
            ['-p', f'compression:={compression}'] if compression else [])
    procs = {}
    for n in names:
        procs[n] = subprocess.Popen([sys.executable, '-m', f'origami_rc_ros.nodes.{n}',
                                     '--ros-args', '--params-file', str(pfile)]
                                    + extra.get(n, []), env=env,
                                    cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if n == 'recorder':
            while not bag.exists():
                time.sleep(0.05)
    if mode == 'listener':
        procs['listener'] = subprocess.Popen([sys.executable, '-c', LISTENER], env=env, cwd=ROOT,
                                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(2.0)
    os.environ.update(ros_env(domain))   # the nodes' domain and loopback-only DDS
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from origami_rc_ros.nodes.common import QOS_LOCKSTEP, TOPICS
    arrivals: list[float] = []
    rclpy.init()
    try:
        node = rclpy.create_node('bench_probe')
        node.create_subscription(JointState, TOPICS['joint_states'],
                                 lambda m: arrivals.append(time.perf_counter()), QOS_LOCKSTEP)
        # one executor for the run (rclpy.spin_once(node) rebuilds the global one's wait set
        # on every call: the probe itself would take a core from the loop it measures)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        t_end = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if arrivals and t_end is None:
                t_end = time.monotonic() + 2.0 + seconds     # 2 s warm-up
            if t_end is not None and time.monotonic() > t_end:
                break
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop({k: p for k, p in procs.items() if k != 'recorder'})
        if 'recorder' in procs:
            stop({'recorder': procs['recorder']})
    a = np.array(arrivals)
    a = a[a > a[0] + 2.0]
    dt = np.diff(a)
    res = {'mode': mode, 'steps_measured': int(len(dt)),
           'steps_per_s': float(len(dt) / (a[-1] - a[0])),
           'round_trip_median_ms': float(np.median(dt) * 1e3),
           'round_trip_p99_ms': float(np.percentile(dt, 99) * 1e3),
           'round_trip_max_ms': float(dt.max() * 1e3)}
    if record:
        from origami_rc_ros.bag import BagReader
        with BagReader(bag) as reader:
            res['recorded_messages'] = reader.message_count
            res['recorded_joint_states'] = sum(t.count for t in reader.topics()
                                               if t.topic == '/joint_states')
    return res


def _with(env: dict, extra: dict) -> dict:
    """``env`` with ``extra`` (a value None removes the variable)."""
    out = {k: v for k, v in env.items() if extra.get(k, '') is not None}
    out.update({k: v for k, v in extra.items() if v is not None})
    return out


def compare_transports(args, tmp: Path, pfile: Path) -> None:
    from origami_rc_ros.dds import LOOPBACK_PROFILE, PROFILE_VARIABLES
    udp_only = tmp / 'loopback_udp_only.xml'
    text = LOOPBACK_PROFILE.read_text()
    text = text.replace('<transport_id>origami_rc_shm</transport_id>\n        ', '')
    assert 'origami_rc_shm</transport_id>\n        <transport_id>origami_rc_loopback' not in text
    udp_only.write_text(text)
    setups = {
        'localhost_range': {'ORIGAMI_RC_DDS': 'network', 'ROS_AUTOMATIC_DISCOVERY_RANGE':
                            'LOCALHOST', **{v: None for v in PROFILE_VARIABLES}},
        'loopback_profile': {},
        'loopback_udp_only': {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
                              **{v: str(udp_only) for v in PROFILE_VARIABLES}},
    }
    runs = []
    for r in range(args.rounds):
        for name, extra in setups.items():
            res = measure(tmp, pfile, args.seconds, 'plain', len(runs), env_extra=extra or None)
            runs.append({'setup': name, **res})
            print(json.dumps(runs[-1]), flush=True)
    out = {'command': f'python bench/bench_lockstep.py --transports --rounds {args.rounds}',
           'seconds_per_run': args.seconds, 'runs': runs}
    for name in setups:
        mine = [x for x in runs if x['setup'] == name]
        out[name] = {k: float(np.median([x[k] for x in mine]))
                     for k in ('steps_per_s', 'round_trip_median_ms', 'round_trip_p99_ms')}
        out[name]['rate_over_localhost_range_per_round'] = [
            a['steps_per_s'] / b['steps_per_s'] for a, b in
            zip(mine, [x for x in runs if x['setup'] == 'localhost_range'])]
    print(json.dumps({k: v for k, v in out.items() if k != 'runs'}, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


def compare_ref(args, tmp: Path, pfile: Path) -> None:
    ref_tree = tmp / 'ref'
    subprocess.run(['git', 'worktree', 'add', '--detach', str(ref_tree), args.ref], cwd=ROOT,
                   check=True, capture_output=True)
    try:
        runs = []
        for r in range(args.rounds):
            for which in ('ref', 'tree'):
                res = measure(tmp, pfile, args.seconds, args.ref_mode, len(runs),
                              pythonpath=str(ref_tree) if which == 'ref' else None)
                runs.append({'nodes': which, **res})
                print(json.dumps(runs[-1]), flush=True)
    finally:
        subprocess.run(['git', 'worktree', 'remove', '--force', str(ref_tree)], cwd=ROOT)

    def med(which: str, key: str) -> float:
        return float(np.median([x[key] for x in runs if x['nodes'] == which]))
    ratios = [b['steps_per_s'] / a['steps_per_s'] for a, b in zip(runs[::2], runs[1::2])]
    out = {'command': f'python bench/bench_lockstep.py --ref {args.ref} --ref-mode '
                      f'{args.ref_mode} --rounds {args.rounds} --seconds {args.seconds}',
           'ref': args.ref, 'mode': args.ref_mode, 'seconds_per_run': args.seconds, 'runs': runs,
           'ref_steps_per_s': med('ref', 'steps_per_s'),
           'tree_steps_per_s': med('tree', 'steps_per_s'),
           'ref_round_trip_median_ms': med('ref', 'round_trip_median_ms'),
           'tree_round_trip_median_ms': med('tree', 'round_trip_median_ms'),
           'rate_ratio_tree_over_ref_per_round': ratios,
           'rate_ratio_tree_over_ref': float(np.median(ratios))}
    print(json.dumps({k: v for k, v in out.items() if k != 'runs'}, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


def loop_parameters(tmp: Path) -> tuple[Path, dict]:
    """The benched loop's parameters file: the quick quadratic readout trained in process,
    driving the 9x9 sheet's simulator unpaced and without markers."""
    trained = pattern_generation('quadratic', settings=default_settings('quadratic', quick=True))
    weights = trained.readout.save(tmp / 'w.npz')
    params = node_parameters('quadratic', quick=True)
    params['simulator']['ros__parameters'].update({'max_steps': 0, 'marker_period': 0.0})
    params['readout']['ros__parameters'].update({'weights_file': str(weights),
                                                 'use_teacher': False})
    return write_parameters(tmp / 'p.yaml', params), params


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=20.0, help='wall seconds measured per run')
    ap.add_argument('--rounds', type=int, default=2, help='pairs of runs without / with recording')
    ap.add_argument('--bag-dir', default=None,
                    help='where the recorder writes (default: a temp dir)')
    ap.add_argument('--ref', default=None, metavar='REV',
                    help='compare runs with the nodes of this commit')
    ap.add_argument('--ref-mode', choices=('plain', 'recording'), default='plain',
                    help='with --ref: the loop alone, or with a recorder of every topic')
    ap.add_argument('--transports', action='store_true',
                    help='compare the DDS set-ups (LOCALHOST range, loopback profile, UDP only)')
    ap.add_argument('--out', default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix='bench_lockstep_'))
    bag_dir = (Path(tempfile.mkdtemp(prefix='bench_bags_', dir=args.bag_dir)) if args.bag_dir
               else None)
    pfile, params = loop_parameters(tmp)
    if args.ref:
        compare_ref(args, tmp, pfile)
        return
    if args.transports:
        compare_transports(args, tmp, pfile)
        return
    runs = []
    for r in range(args.rounds):        # interleaved, so machine noise hits all alike
        for mode in ('plain', 'listener', 'recording'):
            runs.append(measure(tmp, pfile, args.seconds, mode, len(runs), bag_dir))
            print(json.dumps(runs[-1]), flush=True)

    def med(mode: str, key: str) -> float:
        return float(np.median([x[key] for x in runs if x['mode'] == mode]))
    out = {'command': 'python bench/bench_lockstep.py', 'sheet': '9x9', 'sensors': 112,
           'commanded_creases': len(params['simulator']['ros__parameters']['command_joints']),
           'seconds_per_run': args.seconds, 'bag_dir': args.bag_dir or 'temp dir on disk',
           'runs': runs,
           'steps_per_s': med('plain', 'steps_per_s'),
           'round_trip_median_ms': med('plain', 'round_trip_median_ms'),
           'round_trip_p99_ms': med('plain', 'round_trip_p99_ms'),
           'listener_steps_per_s': med('listener', 'steps_per_s'),
           'recording_steps_per_s': med('recording', 'steps_per_s'),
           'recording_round_trip_median_ms': med('recording', 'round_trip_median_ms'),
           'recording_round_trip_p99_ms': med('recording', 'round_trip_p99_ms'),
           'rate_ratio_listener_over_plain': (med('listener', 'steps_per_s')
                                              / med('plain', 'steps_per_s')),
           'rate_ratio_recording_over_plain': (med('recording', 'steps_per_s')
                                               / med('plain', 'steps_per_s')),
           'rate_ratio_recording_over_listener': (med('recording', 'steps_per_s')
                                                  / med('listener', 'steps_per_s'))}
    print(json.dumps({k: v for k, v in out.items() if k != 'runs'}, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
