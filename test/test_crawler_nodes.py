"""The crawler over real DDS: simulator (robot = crawler), readout, task and gait node in
separate processes, against the in-process crawler; and the gait node's pure parts."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
pytest.importorskip('origami_rc_ros.msg')

from origami_rc_ros.msg import AnchorState  # noqa: E402

from origami_rc_ros.bag import BagReader  # noqa: E402
from origami_rc_ros.bag.export import bag_arrays, export_bag  # noqa: E402
from origami_rc_ros.crawler.gait import CrawlerReservoir, run_gait, train_gait  # noqa: E402
from origami_rc_ros.crawler.robot import build_crawler  # noqa: E402
from origami_rc_ros.crawler.state import BodyTracker, GaitPhase, gait_phase  # noqa: E402
from origami_rc_ros.bringup import bringup, crawl_settings, ros_env  # noqa: E402
from origami_rc_ros.nodes.simulator import check_anchor_command  # noqa: E402
from origami_rc_ros.reservoir.readout import Readout  # noqa: E402

from test_nodes import next_domain, node, spin_until  # noqa: E402


def test_check_anchor_command_rules():
    names = build_crawler().anchor_names
    msg = AnchorState(segment=list(names), anchored=[False] * len(names))
    assert check_anchor_command(msg, names) is None
    msg.grip_strength = [1.0] * len(names)
    assert check_anchor_command(msg, names) is None
    msg.grip_strength = [1.0, 2.5] + [1.0] * (len(names) - 2)
    assert 'outside [0, 2]' in check_anchor_command(msg, names)
    msg.grip_strength = [1.0]
    assert 'grip strengths' in check_anchor_command(msg, names)
    msg.grip_strength = []
    msg.anchored = [True]
    assert 'anchored values' in check_anchor_command(msg, names)
    assert 'segments' in check_anchor_command(AnchorState(segment=['x']), names)


def test_body_tracker_velocity_distance_and_phase():
    tr = BodyTracker(window=1.0)
    phase = GaitPhase()
    w = 2 * math.pi / 4.0
    for k in range(3001):                     # 3 s at 1 ms, 2 mm/s along +y, heading 0
        t = k * 1e-3
        s = tr.update(t, 0.0, 0.002 * t, 0.0)
        now, cycles = phase.update(math.sin(w * t), math.cos(w * t))
    assert s.forward_velocity == pytest.approx(0.002, rel=1e-9)
    assert s.distance == pytest.approx(0.006, rel=1e-9)
    assert cycles == pytest.approx(0.75, abs=1e-6)
    assert now == pytest.approx(w * 3.0 - 2 * math.pi, abs=1e-9)
    assert gait_phase(1.0, 0.0) == pytest.approx(math.pi / 2)
    now, later = phase.update(math.nan, math.nan)       # no output: NaN, the count kept
    assert math.isnan(now) and later == cycles
    with pytest.raises(ValueError, match='window'):
        BodyTracker(0.0)


def test_bad_crawler_parameters_stop_the_nodes(tmp_path):
    env = ros_env(next_domain())
    for name, args, field in (
            ('simulator', ['-p', 'robot:=crawler', '-p', 'design_file:=x.yaml'], 'design_file'),
            ('simulator', ['-p', 'robot:=worm'], 'robot'),
            ('simulator', ['-p', 'robot:=crawler', '-p', 'anchors:=glue'], 'anchors'),
            ('simulator', ['-p', 'friction:=0.1'], 'friction'),          # robot sheet
            ('gait', ['-p', 'turn:=3.0'], 'turn'),
            ('gait', ['-p', "command_joints:=['crease_001', 'crease_044']"], 'command_joints'),
            ('readout', ['-p', 'robot:=crawler', '-p', 'sensors:=actuated'], 'sensors')):
        p = node(name, None, env, *args)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 2, out
        assert field in out and 'allowed' in out and 'Traceback' not in out
    from origami_rc_ros.physics.errors import ParameterError
    for task, weights in (('crawl', ''), ('crawl_training', 'w.npz')):
        with pytest.raises(ParameterError, match='replay.*--weights'):
            bringup(task, tmp_path / 'out', replay='bag.mcap', weights_file=weights)
    assert not (tmp_path / 'out').exists()                # refused before anything is written


def test_crawl_over_dds_is_bit_identical_to_in_process_and_recorded(tmp_path):
    """bringup crawl (short spans) with a turn: the readout trained over DDS (teacher forcing with
    the gait node anchoring, solve, closed loop), then the gait from total rest with a fresh
    simulator, readout and gait node, recorded.  Weights, closed-loop outputs, the robot's
    final position and the anchors equal the in-process train_gait / run_gait bit for bit."""
    bag = tmp_path / 'crawl.mcap'
    spans = {'train': 6.0, 'washout': 2.0, 'closed_loop': 1.0}    # short: the bits are the point
    result = bringup('crawl', tmp_path, quick=True, timeout=900, domain_id=next_domain(),
                     overrides=spans, spans={'duration': 6.0}, turn=0.5, record=bag)
    assert all(c == 0 for c in result['exit_codes'].values()), result['exit_codes']
    assert all(c == 0 for c in result['training_run']['exit_codes'].values())
    s = crawl_settings(quick=True, overrides=spans)
    weights, metrics, arrays = train_gait(CrawlerReservoir(s))
    assert np.array_equal(Readout.load(result['files']['readout']).weights, weights)
    assert result['training_run']['score']['mse_combined'] == metrics['mse_combined']
    gait = run_gait(CrawlerReservoir(s), weights, 6.0, turn=0.5)
    with np.load(result['files']['closed_loop'], allow_pickle=False) as d:
        assert np.array_equal(d['output'], gait['record']['z'])
    crawled = json.loads((tmp_path / 'crawl_crawler.json').read_text())
    assert crawled['steps'] == 6000                 # the final pose, not one that came early
    last = crawled['last']
    assert (last['x'], last['y']) == tuple(gait['record']['centroid'][-1, :2])
    # one set of figures with one definition (crawler.state.locomotion): at filing 28.6 mm in
    # process against 35.3 mm over DDS for the same bits.  The heading goes through the
    # PoseStamped quaternion, hence approx in its last bits.
    m = gait['metrics']
    for key in ('distance_m', 'sideways_m', 'off_axis_deg', 'heading_change_deg', 'speed_mm_s',
                'displacement_per_cycle_mm', 'cycles'):
        assert crawled[key] == pytest.approx(m[key], rel=1e-9, abs=1e-12), key
    assert crawled['anchor_duty'] == m['anchor_duty'] and m['cycles'] > 0
    # the cost of transport: the gait node counts the actuators' work from the commands and
    # the fold angles it receives, step by step (a streamed sum: approx in the last bits)
    for key in ('actuator_work_J', 'net_actuator_work_J', 'work_per_metre_J_m',
                'cost_of_transport'):
        assert crawled[key] == pytest.approx(m[key], rel=1e-9), key
    assert m['actuator_work_J'] > 0
    # the paper's MSE from rest (Fig. 7 c), from the closed-loop outputs over DDS
    assert result['crawler']['mse_from_rest'] == m['mse_from_rest'] > 0
    with BagReader(bag) as reader:
        a = bag_arrays(reader)
        _log_times_are_sim_times(reader, s.dt)
    # the top-view animation from the bag alone: one frame per second of the 6 s
    from PIL import Image
    from origami_rc_ros.crawler.animation import animate_crawl_bag
    gif = animate_crawl_bag(bag, tmp_path / 'crawl.gif', frame_period=1.0)
    with Image.open(gif) as im:
        assert im.n_frames == 6 and im.size[0] > 200
    assert np.array_equal(a['body_pose']['position'], gait['record']['centroid'])
    # anchor command k + 1 is the decision after sample k: in process, anchored[k]
    assert np.array_equal(a['anchors']['anchored'][1:], gait['record']['anchored'])
    # the turn goes into the reservoir's input creases (the readout's turn), the grips stay 1
    assert np.all(a['anchors']['grip_strength'] == 1.0)
    assert len(a['crawler_state']['t']) == 600
    # CrawlerState k carries the gait phase of readout output k (not the newest one that had
    # come in when pose k did) and the cycles unwrapped over every output before it
    tracked = GaitPhase()
    want = np.array([tracked.update(*zk) for zk in gait['record']['z']])
    k = np.round(a['crawler_state']['t'] / s.dt - 0.5).astype(int)
    assert np.array_equal(k, np.arange(0, 6000, 10))
    assert np.array_equal(a['crawler_state']['gait_phase'], want[k, 0])
    assert np.array_equal(a['crawler_state']['cycles'], want[k, 1]) and want[-1, 1] > 1
    assert gait['record']['anchored'].any()                   # the anchors did switch
    assert (tmp_path / 'crawl.png').stat().st_size > 0
    written = {p.name for p in export_bag(bag, tmp_path / 'export')}
    assert {'body_pose.csv', 'anchors.csv', 'crawler_state.csv', 'crease_angles.csv'} <= written

    # the bag replayed in lockstep (player in the simulator's place, waiting for the commands of
    # a fresh readout and of a fresh gait node) gives the recorded run again, bit for bit
    again = tmp_path / 'replayed.mcap'
    replayed = bringup('crawl', tmp_path / 'replay', quick=True, timeout=600,
                       domain_id=next_domain(), overrides=spans, turn=0.5, replay=bag,
                       record=again, weights_file=result['files']['readout'])
    assert all(c == 0 for c in replayed['exit_codes'].values()), replayed['exit_codes']
    with np.load(replayed['files']['closed_loop'], allow_pickle=False) as d:
        assert np.array_equal(d['output'], gait['record']['z'])      # the 6 s from the bag
    with BagReader(again) as reader:
        b = bag_arrays(reader)
    assert np.array_equal(b['anchors']['anchored'], a['anchors']['anchored'])
    assert np.array_equal(b['anchors']['grip_strength'], a['anchors']['grip_strength'])
    assert np.array_equal(b['body_pose']['position'], a['body_pose']['position'])
    assert np.array_equal(b['outputs']['output'], a['outputs']['output'])
    assert np.array_equal(b['crease_angles']['position'], a['crease_angles']['position'])
    for key in ('distance', 'gait_phase', 'cycles'):
        assert np.array_equal(b['crawler_state'][key], a['crawler_state'][key]), key
    assert replayed['crawler']['distance_m'] == result['crawler']['distance_m']
    # the player reports its progress as the simulator does (bringup's progress lines)
    progress = json.loads((tmp_path / 'replay' / 'crawl_progress.json').read_text())
    assert progress['step'] == 6000 and progress['state'] == 'done'


def test_paper_anchors_with_friction_over_dds_are_bit_identical_to_in_process(tmp_path):
    """bringup crawl --anchors paper --friction 0.05 (short spans): the simulator holds the
    anchors' centre nodes kinematically, the gait node decides with the paper's band, the
    readout trains with the paper's teacher noise; weights, outputs, the final pose and every
    anchor decision equal the in-process run bit for bit."""
    from origami_rc_ros.crawler.robot import crawler_design
    overrides = {'train': 6.0, 'washout': 2.0, 'closed_loop': 1.0, 'anchors': 'paper',
                 'friction': 0.05}
    result = bringup('crawl', tmp_path, quick=True, timeout=900, domain_id=next_domain(),
                     overrides=overrides, spans={'duration': 6.0})
    assert all(c == 0 for c in result['exit_codes'].values()), result['exit_codes']
    s = crawl_settings(quick=True, overrides=overrides)
    assert s.teacher_noise == 0.01
    design = crawler_design('paper', 0.05)
    weights, metrics, _ = train_gait(CrawlerReservoir(s, design))
    assert np.array_equal(Readout.load(result['files']['readout']).weights, weights)
    assert result['training_run']['score']['mse_combined'] == metrics['mse_combined']
    gait = run_gait(CrawlerReservoir(s, design), weights, 6.0)
    with np.load(result['files']['closed_loop'], allow_pickle=False) as d:
        assert np.array_equal(d['output'], gait['record']['z'])
    last = json.loads((tmp_path / 'crawl_crawler.json').read_text())['last']
    assert (last['x'], last['y']) == tuple(gait['record']['centroid'][-1, :2])
    assert gait['record']['anchored'].any()
    assert result['crawler']['distance_m'] == gait['metrics']['distance_m']


def _log_times_are_sim_times(reader, dt: float) -> None:
    """Every topic of a crawler bag: a stamped message is logged at its stamp (body_pose and
    crawler_state were logged at the latest /clock at filing), the n-th command at the start
    of step n (it was the newest best-effort /clock, lagging by up to 96 ms); the rest
    (markers) never before the newest stamp before them."""
    from origami_rc_ros.bag.writer import header_stamp_ns, stamped_first
    n_commands = 0
    seen = set()
    for conn, t, data in reader.raw():
        seen.add(conn.topic)
        if stamped_first(conn.msgtype):
            assert t == header_stamp_ns(conn.msgtype, data), conn.topic
        elif conn.topic == '/crease_position_controller/commands':
            assert t == round(n_commands * dt * 1e9), (n_commands, t)
            n_commands += 1
    assert {'/joint_states', '/crawler/body_pose', '/gait/crawler_state',
            '/gait/anchor_commands', '/origami/readout_output'} <= seen, seen


def test_gait_node_turn_changed_while_running():
    """The turning input is read per anchor command: set over the parameter service while the
    gait node runs, it changes the grip strengths from the next command on; a value outside
    [-1, 1] is refused and changes nothing."""

    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    from origami_rc_ros.msg import SimulatorStatus
    from origami_rc_ros.nodes.common import QOS_LOCKSTEP, QOS_STATUS, TOPICS, crease_name, stamp
    from origami_rc_ros.bringup import stop

    crawler = build_crawler()
    left = np.asarray(crawler.anchor_side) == 0
    names = [crease_name(k) for k in range(crawler.model.n_creases)]
    domain = next_domain()
    gait = node('gait', None, ros_env(domain))
    os.environ.update(ros_env(domain))   # the nodes' domain and loopback-only DDS
    rclpy.init()
    commands: list[AnchorState] = []
    try:
        n = rclpy.create_node('probe')
        n.create_subscription(AnchorState, TOPICS['anchor_commands'], commands.append,
                              QOS_LOCKSTEP)
        pub_status = n.create_publisher(SimulatorStatus, TOPICS['status'], QOS_STATUS)
        pub_state = n.create_publisher(JointState, TOPICS['joint_states'], QOS_LOCKSTEP)
        client = n.create_client(SetParameters, '/gait/set_parameters')

        def samples(ks) -> None:             # the robot at rest: no anchor switches
            for k in ks:
                pub_state.publish(JointState(header=Header(stamp=stamp((k + 0.5) * 1e-3)),
                                             name=names, position=[2.0] * len(names)))
            spin_until(n, lambda: len(commands) >= ks[-1] + 2, f'anchor command {ks[-1] + 1}')

        def set_turn(value: float):
            assert client.wait_for_service(timeout_sec=30.0)
            param = Parameter(name='turn', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=value))
            future = client.call_async(SetParameters.Request(parameters=[param]))
            spin_until(n, future.done, 'set_parameters answer')
            return future.result().results[0]

        spin_until(n, lambda: pub_status.get_subscription_count() >= 1 and
                   pub_state.get_subscription_count() >= 1, 'gait node not matched')
        pub_status.publish(SimulatorStatus(state=SimulatorStatus.WAITING, step=0))
        spin_until(n, lambda: len(commands) >= 1, 'anchor command 0')
        samples(range(0, 5))
        assert set_turn(0.5).successful
        samples(range(5, 10))
        refused = set_turn(1.5)
        assert not refused.successful and refused.reason, refused
        samples(range(10, 15))
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop({'gait': gait})
    grips = np.array([c.grip_strength for c in commands[:16]])
    assert np.all(grips[:6] == 1.0)                       # commands 0..5: turn 0
    turned = np.where(left, 0.5, 1.5)
    assert np.all(grips[6:] == turned), grips[6:, :4]      # from command 6 on: turn 0.5, kept
    assert not any(any(c.anchored) for c in commands)
