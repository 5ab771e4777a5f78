"""Lockstep closed loop over DDS (issue 4): simulator and readout nodes as processes.

    python bench/bench_lockstep.py [--seconds 20] [--rounds 2] [--ceiling] [--realtime]
        [--json docs/bench_lockstep.json]
    python bench/bench_lockstep.py --ref REV [--rounds 4] [--out docs/bench_message_path.json]
    python bench/bench_lockstep.py --transports [--rounds 3] [--out docs/bench_transports.json]

Every run alternates a bare rclpy ping-pong between two processes (the DDS ceiling of a loop
with these messages: a JointState of 112 creases out, 34 commands back) with the lockstep
loop, and reports their ratio.  ``--ceiling``: only those two.  ``--realtime``: also the
simulator as a robot on the wall clock at 1 kHz with the same readout: deadline misses and
the loop's latency distribution (docs/NODES.md, "Real time").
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


# the bare rclpy ping-pong: the other end echoes every JointState with a command-sized
# Float64MultiArray, typed messages in callbacks on an events executor, the loop's QoS
PONG = """
import rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from origami_rc_ros.nodes.common import QOS_LOCKSTEP
rclpy.init()
n = rclpy.create_node('bench_pong')
pub = n.create_publisher(Float64MultiArray, 'bench/pong', QOS_LOCKSTEP)
reply = Float64MultiArray(data=[0.5] * 34)
n.create_subscription(JointState, 'bench/ping', lambda m: pub.publish(reply), QOS_LOCKSTEP)
ex = EventsExecutor(); ex.add_node(n)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
except BaseException:
    pass
"""


def ping_pong(seconds: float, run: int) -> dict:
    """A bare rclpy ping-pong between this process and another: a JointState of the loop's
    size (112 names, positions, velocities) out, a Float64MultiArray of 34 back, the next
    ping from the reply's callback; round trips per second after a 2 s warm-up."""
    domain = 150 + (os.getpid() + run) % 80
    env = ros_env(domain)
    pong = subprocess.Popen([sys.executable, '-c', PONG], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ.update(env)
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from origami_rc_ros.nodes.common import QOS_LOCKSTEP
    arrivals: list[float] = []
    rclpy.init()
    try:
        node = rclpy.create_node('bench_ping')
        pub = node.create_publisher(JointState, 'bench/ping', QOS_LOCKSTEP)
        ping = JointState(name=[f'crease_{k:03d}' for k in range(112)], position=[0.1] * 112,
                          velocity=[0.0] * 112)

        def on_pong(_msg) -> None:
            arrivals.append(time.perf_counter())
            pub.publish(ping)
        node.create_subscription(Float64MultiArray, 'bench/pong', on_pong, QOS_LOCKSTEP)
        executor = EventsExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() == 0 or node.count_publishers('bench/pong') == 0:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError('ping-pong: the other process was not discovered')
        time.sleep(0.5)
        pub.publish(ping)
        t_end = time.monotonic() + 2.0 + seconds
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop({'pong': pong})
    a = np.array(arrivals)
    a = a[a > a[0] + 2.0]
    dt = np.diff(a)
    return {'mode': 'pingpong', 'steps_measured': int(len(dt)),
            'steps_per_s': float(len(dt) / (a[-1] - a[0])),
            'round_trip_median_ms': float(np.median(dt) * 1e3),
            'round_trip_p99_ms': float(np.percentile(dt, 99) * 1e3),
            'round_trip_max_ms': float(dt.max() * 1e3)}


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


def measure_bare(tmp: Path, params: dict, seconds: float, run: int,
                 pythonpath: str | None = None) -> dict:
    """The lockstep loop with nothing else on its topics: the rate from the simulator's own
    status (steps and sim time, once a second and on every change), measured between the
    first status after a 2 s warm-up and the last one ``seconds`` later; the probe reads only
    the status, so it takes no CPU from the loop (the per-sample probe of ``measure`` is a
    third reader of every sample)."""
    from rclpy.executors import SingleThreadedExecutor
    p = json.loads(json.dumps(params))
    p['simulator']['ros__parameters']['max_steps'] = 0
    pfile = write_parameters(tmp / f'bare{run}.yaml', p)
    env = ros_env(150 + (os.getpid() + run) % 80)
    if pythonpath:
        env['PYTHONPATH'] = pythonpath
    procs = {n: subprocess.Popen([sys.executable, '-m', f'origami_rc_ros.nodes.{n}',
                                  '--ros-args', '--params-file', str(pfile)], env=env, cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for n in ('simulator', 'readout')}
    os.environ.update(ros_env(150 + (os.getpid() + run) % 80))
    import rclpy
    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_STATUS, TOPICS
    seen: list[tuple[float, int]] = []
    rclpy.init()
    try:
        node = rclpy.create_node('bench_status_probe')
        node.create_subscription(SimulatorStatus, TOPICS['status'], lambda m: seen.append(
            (time.perf_counter(), int(m.step))) if m.state == SimulatorStatus.RUNNING else None,
            QOS_STATUS)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + 120
        while (not seen or seen[-1][0] < seen[0][0] + 2.0 + seconds) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop(procs)
    window = [x for x in seen if x[0] >= seen[0][0] + 2.0]
    (t0, k0), (t1, k1) = window[0], window[-1]
    return {'mode': 'bare', 'steps_measured': k1 - k0, 'steps_per_s': (k1 - k0) / (t1 - t0)}


def measure_realtime(tmp: Path, params: dict, seconds: float, run: int) -> dict:
    """The same closed loop with the simulator standing in for a robot (mode realtime, 1 kHz
    on the wall clock): its deadline misses and the loop's latency (nodes/realtime.py)."""
    timing = tmp / f'timing{run}.json'
    p = json.loads(json.dumps(params))
    p['simulator']['ros__parameters'].update({
        'mode': 'realtime', 'real_time_factor': 1.0, 'timing_file': str(timing),
        'max_steps': int(round((seconds + 2.0) / 1e-3))})
    p['readout']['ros__parameters']['realtime'] = True
    pfile = write_parameters(tmp / f'realtime{run}.yaml', p)
    env = ros_env(150 + (os.getpid() + run) % 80)
    procs = {n: subprocess.Popen([sys.executable, '-m', f'origami_rc_ros.nodes.{n}',
                                  '--ros-args', '--params-file', str(pfile)], env=env, cwd=ROOT,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for n in ('simulator', 'readout')}
    try:
        procs['simulator'].wait(timeout=seconds + 180)
    finally:
        stop(procs)
    t = json.loads(timing.read_text())['commands']
    return {'mode': 'realtime', 'steps_measured': t['steps'], 'timing': t}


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
    ap.add_argument('--ceiling', action='store_true',
                    help='only the bare ping-pong and the plain loop, alternating')
    ap.add_argument('--realtime', action='store_true',
                    help='also the real-time closed loop (simulator mode realtime at 1 kHz): '
                    'deadline misses and latency')
    ap.add_argument('--out', '--json', dest='out', default=None)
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
    modes = ('pingpong', 'bare') if args.ceiling else ('pingpong', 'bare', 'plain', 'listener',
                                                       'recording')
    for r in range(args.rounds):        # interleaved, so machine noise hits all alike
        for mode in modes:
            runs.append(ping_pong(args.seconds, len(runs)) if mode == 'pingpong' else
                        measure_bare(tmp, params, args.seconds, len(runs)) if mode == 'bare'
                        else measure(tmp, pfile, args.seconds, mode, len(runs), bag_dir))
            print(json.dumps(runs[-1]), flush=True)

    for r in range(args.rounds if args.realtime else 0):
        runs.append(measure_realtime(tmp, params, args.seconds, len(runs)))
        print(json.dumps(runs[-1]), flush=True)

    def med(mode: str, key: str) -> float:
        return float(np.median([x[key] for x in runs if x['mode'] == mode]))
    pairs = [(a, b) for a, b in zip([x for x in runs if x['mode'] == 'pingpong'],
                                    [x for x in runs if x['mode'] == 'bare'])]
    out = {'command': ' '.join(['python bench/bench_lockstep.py'] + sys.argv[1:]),
           'sheet': '9x9', 'sensors': 112,
           'commanded_creases': len(params['simulator']['ros__parameters']['command_joints']),
           'seconds_per_run': args.seconds, 'bag_dir': args.bag_dir or 'temp dir on disk',
           'runs': runs,
           'pingpong_steps_per_s': med('pingpong', 'steps_per_s'),
           'pingpong_round_trip_median_ms': med('pingpong', 'round_trip_median_ms'),
           'lockstep_steps_per_s': med('bare', 'steps_per_s'),
           'rate_ratio_lockstep_over_pingpong_per_round': [b['steps_per_s'] / a['steps_per_s']
                                                           for a, b in pairs],
           'rate_ratio_lockstep_over_pingpong': float(np.median(
               [b['steps_per_s'] / a['steps_per_s'] for a, b in pairs])),
           **({} if args.ceiling else {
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
                                                  / med('listener', 'steps_per_s'))})}
    if args.realtime:
        out['realtime'] = [x['timing'] for x in runs if x['mode'] == 'realtime']
    print(json.dumps({k: v for k, v in out.items() if k != 'runs'}, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=2) + '\n')


if __name__ == '__main__':
    main()
