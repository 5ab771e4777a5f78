"""``readout`` node: the linear readout z* = W^T [1 phi] and the feedback it commands.

Subscribes to the sensor creases (sensor_msgs/JointState, by name, so it runs unchanged
against a real sheet), publishes the actuation commands (std_msgs/Float64MultiArray, absolute
rest angles of input then feedback creases, the order of its read-only ``command_joints``) and
ReadoutOutput.  Training mode: commands follow the TeacherSignal of the task node (teacher
forcing, with the same teacher noise as the in-process training), states are collected, and
the SolveReadout service fits the weights and switches to the closed loop.  With
``weights_file`` it starts in the closed loop.

Lockstep: command k + 1 is published as soon as sample k (and, when a task node drives the
run, TeacherSignal k + 1) have arrived.  The first command goes out when the simulator reports
that it waits at step 0.  No message ends the node: a sample it cannot use (names without the
layout's creases, missing or non-finite positions) or that is not the next step's (a
duplicate, a second publisher's on joint_states), and a second teacher signal for a step, are
refused with a throttled warning and counted in every ReadoutOutput (``refused_messages``),
which makes the task's score invalid.
"""

from __future__ import annotations

import math
import time

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from origami_rc_ros.msg import ReadoutOutput, SimulatorStatus, TaskScore, TeacherSignal
from origami_rc_ros.srv import SolveReadout

from ..config import load_config
from ..errors import MessageRefused
from ..physics.errors import ParameterError
from ..physics.geometry import build_sheet
from ..physics.model import build_model
from ..reservoir.layout import draw_layout
from ..reservoir.loop import Reservoir
from ..reservoir.readout import Readout, fit_readout, mse
from .common import (ACK_EVERY, AckGate, QOS_LOCKSTEP, QOS_REALTIME, QOS_ROS2_CONTROL,
                     QOS_STATUS, TOPICS, ReaderWaitSet, SequencedReader,
                     crease_name, declare, declare_dt, run_node, stamp_parts,
                     start_when_matched, reject_unknown_parameters)
from .raw import JointStateReader, RawMessage, RawReadoutOutput

__all__ = ['ReadoutNode', 'check_solve_request', 'check_teacher', 'main']



class ReadoutNode(Node):
    def __init__(self) -> None:
        super().__init__('readout')
        self.declare_node_parameters()
        self.build()
        self.wire()

    def declare_node_parameters(self) -> None:
        """Every parameter, checked as at start-up, and the crease layout they define (the
        command order is checked against it)."""
        design_file = declare(self, 'design_file', '', 'design YAML (empty: base design)',
                              read_only=True)
        robot = declare(self, 'robot', 'sheet', "sheet (the design file's) or crawler "
                        '(docs/CRAWLER.md: its own feedback layout from layout_seed, '
                        'feedback_fraction and w_fb)', read_only=True,
                        choices=('sheet', 'crawler'))
        if robot == 'crawler' and design_file:
            raise ParameterError('design_file', design_file, "'' with robot = crawler")
        self.cfg = load_config(design_file or None)
        self.dt = declare_dt(self, self.cfg.simulation.dt)
        n_out = declare(self, 'n_outputs', 2, 'readout outputs', read_only=True, int_range=(1, 16))
        seed = declare(self, 'layout_seed', 0, 'crease layout seed', read_only=True,
                       int_range=(0, 2**31 - 1))
        fb_frac = declare(self, 'feedback_fraction', 0.3, 'feedback creases / N', read_only=True,
                          float_range=(0.0, 1.0))
        in_frac = declare(self, 'input_fraction', 0.0, 'input creases / N', read_only=True,
                          float_range=(0.0, 1.0))
        sensors = declare(self, 'sensors', 'all', "'all' or 'actuated'", read_only=True,
                          choices=('all', 'actuated'))
        w_fb = declare(self, 'w_fb', 0.5, 'feedback weight scale [rad]', read_only=True,
                       float_range=(0.0, 3.14))
        w_in = declare(self, 'w_in', 0.5, 'input weight scale [rad]', read_only=True,
                       float_range=(0.0, 3.14))
        self.scale = declare(self, 'feedback_scale', 3.0, 'feedback is W_fb tanh(z / scale)',
                             read_only=True, float_range=(1e-6, 1e6))
        self.state_noise = declare(self, 'state_noise', 1e-5, 'state noise amplitude [rad]',
                                   read_only=True, float_range=(0.0, 1.0))
        self.teacher_noise = declare(self, 'teacher_noise', 0.003, 'teacher noise std (scaled)',
                                     read_only=True, float_range=(0.0, 10.0))
        self.noise_seed = declare(self, 'noise_seed', 1, 'noise seed', read_only=True,
                                  int_range=(0, 2**31 - 1))
        self.train_steps = declare(self, 'train_steps', 100000, 'teacher-forced steps',
                                   read_only=True, int_range=(1, 10**7))
        self.use_teacher = declare(self, 'use_teacher', True,
                                   'wait for the task node\'s TeacherSignal every step',
                                   read_only=True)
        self.weights_file = declare(self, 'weights_file', '',
                                    'start in closed loop with these weights', read_only=True)
        self.weights_out = declare(self, 'weights_out', '', 'save the solved readout here',
                                   read_only=True)
        self.min_subscribers = declare(
            self, 'min_subscribers', 0, 'wait for this many command subscribers before the '
            'first command (e.g. simulator and a recorder)', read_only=True, int_range=(0, 1000))
        self.realtime = declare(self, 'realtime', False, 'the plant runs on the wall clock '
                                '(simulator mode realtime, or hardware): no waiting for '
                                'acknowledgements; lost samples are counted, not waited for',
                                read_only=True)
        self.interface = declare(
            self, 'interface', 'lockstep', "lockstep: this project's simulator (sim-time stamps, "
            "lockstep QoS); ros2_control: a real sheet's joint_state_broadcaster and "
            "forward_command_controller (their QoS, samples in arrival order, trained weights)",
            read_only=True, choices=('lockstep', 'ros2_control'))
        if self.interface == 'ros2_control':
            if not self.weights_file:
                raise ParameterError('weights_file', self.weights_file,
                                     'trained readout weights (.npz) with interface = '
                                     'ros2_control')
            if self.use_teacher:
                raise ParameterError('use_teacher', self.use_teacher,
                                     'False with interface = ros2_control (no task node drives '
                                     'the hardware)')
            self.realtime = True       # the hardware's clock does not wait either
        # saved with the weights, under the reservoir.tasks.TaskSettings names, so that a
        # stability run (over DDS or in process) rebuilds the same crease layout
        self.settings = {'seed': seed, 'feedback_fraction': fb_frac, 'input_fraction': in_frac,
                         'sensors': sensors, 'w_fb': w_fb, 'w_in': w_in,
                         'feedback_scale': self.scale, 'state_noise': self.state_noise,
                         'teacher_noise': self.teacher_noise, 'noise_seed': self.noise_seed}
        self.delay_steps = 0
        self.mirror_strip = 0             # creases per strip of a mirror-symmetric crawler
        self.gait = None                  # the crawler's GaitSettings
        if robot == 'crawler':
            from ..crawler.gait import CrawlerReservoir, GaitSettings
            if n_out != 2 or sensors != 'all':
                raise ParameterError('n_outputs/sensors', (n_out, sensors),
                                     "2 and 'all' with robot = crawler")
            gait = GaitSettings()
            delay = declare(self, 'delay', gait.delay, 'the readout also reads the sample this '
                            'many s ago (crawler; docs/CRAWLER.md)', read_only=True,
                            float_range=(0.0, 1.0))
            reverse = declare(self, 'reverse_wave', gait.reverse_wave, 'z2 drives the front '
                              'feedback groups, z1 the back ones (crawler)', read_only=True)
            hold = declare(self, 'input_hold', gait.input_hold, 'the training input holds each '
                           'value this many s (crawler with input creases)', read_only=True,
                           float_range=(1e-3, 1e4))
            self.turn = declare(
                self, 'turn', 0.0, 'turning input u in [-1, 1] (> 0: left) on the input '
                'creases once in closed loop (crawler with input creases)',
                on_set=lambda v: setattr(self, 'turn', float(v)), float_range=(-1.0, 1.0))
            gait = GaitSettings(seed=seed, feedback_fraction=fb_frac, w_fb=w_fb, dt=self.dt,
                                delay=delay, reverse_wave=reverse, input_fraction=in_frac,
                                w_in=w_in, input_hold=hold)
            gait.validate()
            self.gait = gait
            self.delay_steps = gait.delay_steps
            self.settings.update(delay=delay, reverse_wave=reverse, input_hold=hold)
            crawler = CrawlerReservoir(gait)
            if crawler.crawler.design.mirrored:
                self.mirror_strip = crawler.crawler.strip_creases
            self.layout = crawler.layout()
            self.model = crawler.crawler.model
            self.design = crawler.crawler.design.to_dict()
        else:
            self.sheet = build_sheet(self.cfg.geometry, self.cfg.imperfection)
            self.layout = draw_layout(self.sheet.rest_angles[:self.sheet.n_creases],
                                      n_outputs=n_out, feedback_fraction=fb_frac,
                                      input_fraction=in_frac, sensors=sensors, w_in=w_in,
                                      w_fb=w_fb, seed=seed)
            self.model = None
            self.design = self.cfg.to_dict()
        self.n_out = n_out
        names = declare(self, 'command_joints', [crease_name(k) for k in self.layout.actuated_ids],
                        'command order (must be the simulator\'s command_joints)', read_only=True)
        if list(names) != [crease_name(k) for k in self.layout.actuated_ids]:
            raise ParameterError('command_joints', list(names),
                                 f'the layout\'s input + feedback creases '
                                 f'{[crease_name(k) for k in self.layout.actuated_ids]}')
        reject_unknown_parameters(self)

    def build(self) -> None:
        """The reservoir of the layout, the loaded weights, the noise stream and the run's
        bookkeeping."""
        n_out = self.n_out
        if self.model is None:
            self.model = build_model(self.sheet, self.cfg.materials, self.cfg.boundary,
                                     actuated=self.layout.actuated_ids)
        self.res = Reservoir(self.model, self.layout, self.dt)
        self.sensor_names = [crease_name(k) for k in self.layout.sensor_ids]
        # samples read from their CDR bytes and commands sent as CDR (nodes/raw.py)
        self.states = JointStateReader(self.res.dt, self.match_names)
        n_cmd = len(self.layout.actuated_ids)
        self.raw_command = RawMessage(Float64MultiArray(
            layout=MultiArrayLayout(dim=[MultiArrayDimension(label='creases', size=n_cmd,
                                                             stride=n_cmd)]),
            data=[0.0] * n_cmd), ['data'], stamp=False)
        self.raw_output = RawReadoutOutput(n_out)
        self.weights: np.ndarray | None = None
        if self.weights_file:
            ro = Readout.load(self.weights_file, design=self.design,
                              layout=self.layout.to_dict())
            if ro.delay_steps != self.delay_steps:
                raise ParameterError('weights.delay_steps', ro.delay_steps,
                                     f'{self.delay_steps} (this node\'s delay)')
            self.weights = ro.weights
            self.scale = float(ro.meta.get('settings', {}).get('feedback_scale', self.scale))
        # the same random stream as the in-process training: teacher noise first, then the fit
        self.rng = np.random.default_rng(self.noise_seed)
        # the crawler's turning input while teacher-forced, as train_gait (crawler.gait)
        self.training_u = None
        if self.gait is not None and len(self.layout.input_ids):
            from ..crawler.gait import training_input
            self.training_u = training_input(self.train_steps, self.gait)
        self.noise = self.rng.standard_normal((self.train_steps, n_out)) \
            if self.teacher_noise > 0 else np.zeros((self.train_steps, n_out))
        self.phis: list[np.ndarray] = []
        self.targets: dict[int, np.ndarray] = {}
        self.teacher: dict[int, TeacherSignal] = {}
        self.samples: dict[int, np.ndarray] = {}     # training samples (until solved)
        self.recent: dict[int, np.ndarray] = {}      # the last delay_steps + 1 samples
        self.first_sample: np.ndarray | None = None
        self.last_k = -1
        self.refused = 0               # messages refused (ReadoutOutput.refused_messages)
        self.z_last = np.zeros(n_out)
        self.last_u: np.ndarray | None = None      # the last input given (real time: held)
        self.next_command = 0
        self.started = False
        self.finished = False          # set when the run is done: the spin loop ends
        self.start_armed = False

    def wire(self) -> None:
        """Publishers, subscriptions and the solve service."""
        hardware = self.interface == 'ros2_control'
        # ros2_control: joint_state_broadcaster publishes and forward_command_controller
        # subscribes with rclcpp::SystemDefaultsQoS (volatile: a transient-local reader would
        # not match the broadcaster)
        self.pub_cmd = self.create_publisher(Float64MultiArray, TOPICS['commands'],
                                             QOS_ROS2_CONTROL if hardware else QOS_LOCKSTEP)
        self.pub_out = self.create_publisher(ReadoutOutput, TOPICS['readout'], QOS_LOCKSTEP)
        # real time: the plant does not wait, so neither may the commands (common.AckGate);
        # the outputs keep their gate: the task scores every one, and after a solve they go
        # out in a burst (the test span) that a keep-last queue would partly overwrite
        self.gate = AckGate(self, every=0 if self.realtime else ACK_EVERY)
        self.out_gate = AckGate(self)
        # the two inputs of every command are read by the node's own loop (run): waiting on
        # the readers, not on the executor, took a fifth off each lockstep step
        # (docs/BENCHMARKS.md, "Lockstep at the DDS ceiling"); the executor runs the rest
        self.sample_reader = SequencedReader(
            self, JointState, TOPICS['joint_states'], QOS_ROS2_CONTROL if hardware else
            QOS_REALTIME if self.realtime else QOS_LOCKSTEP)
        self.teacher_reader = SequencedReader(self, TeacherSignal, TOPICS['teacher'],
                                              QOS_LOCKSTEP, raw=False)
        self.input_wait = ReaderWaitSet(self, [self.sample_reader, self.teacher_reader])
        self.create_subscription(SimulatorStatus, TOPICS['status'], self.on_status, QOS_STATUS)
        self.create_service(SolveReadout, TOPICS['solve'], self.on_solve)
        self.create_subscription(TaskScore, TOPICS['score'], self.on_score, QOS_STATUS)
        self.get_logger().info(
            f'{len(self.layout.feedback_ids)} feedback, {len(self.layout.input_ids)} input, '
            f'{len(self.layout.sensor_ids)} sensor creases; '
            + ('closed loop (weights loaded)' if self.weights is not None else 'training'))

    # -- the loop
    def run(self) -> None:
        """Takes teacher signals and samples as they arrive (each handled as a callback
        would be) and turns the executor, for status, the solve service, the score and
        parameters, every 20 ms and whenever a command waits for a teacher signal."""
        self.loop_executor = EventsExecutor(context=self.context)    # run_node ends it
        self.loop_executor.add_node(self)
        spun = 0.0
        while rclpy.ok(context=self.context) and not self.finished:
            now = time.monotonic()
            if now - spun >= 0.02:
                spun = now
                self.loop_executor.spin_once(timeout_sec=0.0)
            if self.take_inputs() == 0:
                self.input_wait.wait(0.02)

    def take_inputs(self) -> int:
        got = 0
        for msg, _ in self.teacher_reader.take():
            self.on_teacher(msg)
            got += 1
        for data, _ in self.sample_reader.take():
            self.on_state(data)
            got += 1
        return got

    def destroy_node(self) -> None:
        for r in (getattr(self, 'input_wait', None), getattr(self, 'sample_reader', None),
                  getattr(self, 'teacher_reader', None)):
            if r is not None:
                r.destroy()
        super().destroy_node()

    # -- callbacks (thin)
    def on_status(self, msg: SimulatorStatus) -> None:
        if not self.start_armed and msg.state == SimulatorStatus.WAITING and msg.step == 0:
            self.start_armed = True
            start_when_matched(self, self.pub_cmd, self.min_subscribers, self.start)

    def start(self) -> None:
        self.started = True
        self.try_command()

    def on_score(self, msg: TaskScore) -> None:
        """The task's final score ends the run: the node exits once its commands and outputs
        are acknowledged by every reader (a recorder among them)."""
        if msg.final:
            for pub in (self.pub_cmd, self.pub_out):
                pub.wait_for_all_acked(Duration(seconds=10))
            self.finished = True

    def on_teacher(self, msg: TeacherSignal) -> None:
        k = int(msg.step)
        if self.realtime and self.weights is not None and k < self.next_command:
            return                        # real time: came after its step was commanded
        why = check_teacher(msg, k < self.next_command or k in self.teacher, self.n_out)
        if why is not None:
            self.refuse(why)
            return
        self.teacher[k] = msg
        if msg.step >= 1 and len(msg.teacher) and self.weights is None:
            self.targets[int(msg.step) - 1] = np.array(msg.teacher, dtype=float)
        self.try_command()

    def on_state(self, data: bytes) -> None:
        try:
            if self.interface == 'ros2_control':
                # the hardware's stamps are its clock's: samples count in arrival order, and
                # the first one (the sheet at rest) starts the closed loop
                k, phi = self.last_k + 1, self.states.read(data)[1]
                if not self.started:
                    self.started, self.next_command = True, 1
            else:
                k, phi = self.states.read_next(data, self.last_k, allow_gaps=self.realtime)
        except MessageRefused as exc:
            self.refuse(str(exc))
            return
        if k > self.last_k + 1:          # real time: samples lost, the run is not the one asked
            self.refuse(f'joint_states: {k - self.last_k - 1} sample(s) lost before step {k}')
        self.last_k = k
        if self.delay_steps:
            self.recent[k] = phi
            self.recent.pop(k - self.delay_steps - 1, None)
            if k == 0:
                self.first_sample = phi
        if self.weights is None:
            self.samples[k] = phi
            self.try_command()
            return
        self.z_last = self.res.output(self.weights, self.state(k, phi))
        # the command first: the plant waits for it, the output's readers do not
        self.try_command()
        self.publish_output(k, self.z_last * self.scale, len(self.layout.feedback_ids) > 0)

    def on_solve(self, request: SolveReadout.Request, response: SolveReadout.Response):
        why = check_solve_request(request.washout_s, request.fit_s, request.ridge, request.noise)
        if why is not None:               # refused, not a crash: the node keeps its state
            response.success = False
            response.message = why
            self.get_logger().warn(f'SolveReadout refused: {why}')
            return response
        dt = self.res.dt
        w0, w1 = (int(round(request.washout_s / dt)),
                  int(round((request.washout_s + request.fit_s) / dt)))
        ks = [k for k in range(w0, w1)]
        missing = [k for k in ks if k not in self.samples or k not in self.targets]
        if not ks or missing:
            response.success = False
            response.message = f'{len(missing)} of {len(ks)} samples/targets missing for the fit'
            return response
        states = np.stack([self.state(k, self.samples[k]) for k in ks])
        targets = np.stack([self.targets[k] for k in ks]) / self.scale
        self.weights = fit_readout(states, targets,
                                   noise=request.noise if request.noise >= 0 else self.state_noise,
                                   ridge=max(request.ridge, 0.0), rng=self.rng)
        if self.mirror_strip:             # a mirror-symmetric crawler: as train_gait does
            from ..crawler.gait import mirror_symmetric
            self.weights = mirror_symmetric(self.weights, self.mirror_strip)
        fitted = self.weights[0] + states @ self.weights[1:]
        response.train_mse = (mse(targets, fitted) * self.scale ** 2).tolist()
        response.n_samples = len(ks)
        response.success = True
        response.message = 'readout solved; closed loop from the next command on'
        self.z_last = self.res.output(self.weights,
                                      self.state(self.last_k, self.samples[self.last_k]))
        # open loop: the samples that came before the solve (a burst of up to the test span;
        # the gate keeps it within the topic's history for a slow reader such as a recorder)
        for k in sorted(kk for kk in self.samples if kk >= w1):
            self.publish_output(k, self.res.output(self.weights, self.state(k, self.samples[k]))
                                * self.scale, False)
        self.samples.clear()      # training data is not needed (nor kept) after the solve
        self.targets.clear()
        if self.weights_out:
            Readout(weights=self.weights, layout=self.layout.to_dict(), design=self.design,
                    task='readout_node', meta={'settings': {**self.settings, 'dt': self.res.dt}},
                    delay_steps=self.delay_steps).save(self.weights_out)
        self.get_logger().info(f'solved readout on {len(ks)} samples, '
                               f'train MSE {response.train_mse}')
        return response

    # -- logic
    def state(self, k: int, phi: np.ndarray) -> np.ndarray:
        """The readout's state of sample k: phi_k, or with a delay d [phi_k, phi_(k-d)] (the
        run's first sample standing for the ones before it), as crawler.gait.delayed_states
        in process."""
        if not self.delay_steps:
            return phi
        j = k - self.delay_steps
        past = (self.first_sample if j < 0 else
                self.recent[j] if j in self.recent else self.samples[j])
        return np.concatenate([phi, past])

    def refuse(self, why: str) -> None:
        self.refused += 1
        self.get_logger().warn(f'refused message ({self.refused} so far): {why}',
                               throttle_duration_sec=1.0)

    def match_names(self, names: list[str]) -> np.ndarray:
        pos = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.sensor_names if n not in pos]
        if missing:
            raise ParameterError('joint_states.name', missing[:5],
                                 'all sensor creases of the layout')
        return np.array([pos[n] for n in self.sensor_names], dtype=np.int64)

    def try_command(self) -> None:
        """Publishes command k = next_command when everything it depends on has arrived."""
        while self.started:
            k = self.next_command
            if k > 0 and self.last_k < k - 1:
                return
            sig = self.teacher.get(k)
            # real time, once solved: the controller does not wait for a late signal of the
            # task node (its input is held, as hardware would hold it)
            late_ok = self.realtime and self.weights is not None
            if self.use_teacher and sig is None and not late_ok:
                return
            closed = self.weights is not None and (sig is None
                                                   or sig.phase == TeacherSignal.CLOSED_LOOP
                                                   or not self.use_teacher)
            if closed:
                z_cmd = self.z_last if k > 0 else np.zeros_like(self.z_last)
            else:
                teacher = (np.array(sig.teacher, dtype=float) if len(sig.teacher)
                           else np.zeros_like(self.z_last))
                z_cmd = teacher / self.scale
                if self.teacher_noise > 0 and 1 <= k <= len(self.noise) and len(sig.teacher):
                    z_cmd = z_cmd + self.teacher_noise * self.noise[k - 1]
            u = None
            if self.training_u is not None:        # the crawler: training input, then the turn
                u = np.array([self.training_u[k] if not closed and k < len(self.training_u)
                              else self.turn])
            elif sig is not None and len(sig.input):   # one value for all input creases, or each
                u = np.array(sig.input, dtype=float) if len(sig.input) == 1 \
                    else np.array(sig.input, dtype=float)[None, :]
                self.last_u = u
            elif sig is None and late_ok:
                u = self.last_u
            cmd_in = (self.res.input_commands(u, 1)[0] if len(self.layout.input_ids)
                      else np.zeros(0))
            cmd_fb = (self.res.feedback_commands(z_cmd[None, :])[0]
                      if len(self.layout.feedback_ids) else np.zeros(0))
            self.gate.publish(self.pub_cmd,
                              self.raw_command.serialize(data=np.concatenate([cmd_in, cmd_fb])))
            self.teacher.pop(k - 2, None)
            self.next_command = k + 1

    def publish_output(self, k: int, z: np.ndarray, closed: bool) -> None:
        # stamped with the sample's sim time; from the CDR template (nodes/raw.py)
        self.out_gate.publish(self.pub_out, self.raw_output.serialize(
            stamp_parts((k + 0.5) * self.res.dt), int(k), z, math.nan, closed, self.refused))


def check_solve_request(washout_s: float, fit_s: float, ridge: float,
                        noise: float) -> str | None:
    """Why a SolveReadout request cannot be used, or None (pure: tested without ROS)."""
    for name, value, ok, allowed in (
            ('washout_s', washout_s, math.isfinite(washout_s) and washout_s >= 0, '>= 0 s'),
            ('fit_s', fit_s, math.isfinite(fit_s) and fit_s > 0, '> 0 s'),
            ('ridge', ridge, math.isfinite(ridge), 'finite (<= 0: pseudo-inverse)'),
            ('noise', noise, math.isfinite(noise), 'finite (< 0: the node\'s state_noise)')):
        if not ok:
            return f'{name} = {value!r} is invalid: allowed {allowed}'
    return None


def check_teacher(msg: TeacherSignal, seen: bool, n_outputs: int) -> str | None:
    """Why a teacher signal cannot be used, or None (pure: tested without ROS): one for a
    step already given (or commanded), or with values of the wrong length or not finite."""
    if seen:
        return f'teacher signal for step {msg.step} again (a second publisher on the topic?)'
    for name, values, n in (('teacher', msg.teacher, n_outputs),
                            ('reference', msg.reference, n_outputs), ('input', msg.input, None)):
        if len(values) and n is not None and len(values) != n:
            return f'teacher signal {name} has {len(values)} values, expected {n} (n_outputs)'
        if not all(math.isfinite(v) for v in values):
            return f'teacher signal {name} is NaN or Inf'
    return None


def msg_step(msg: JointState, dt: float) -> int:
    """Step index of a sample from its stamp t = (k + 1/2) dt."""
    t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return int(round(t / dt - 0.5))


def main(args=None) -> int:
    return run_node(ReadoutNode, lambda node: node.run(), args)


if __name__ == '__main__':
    raise SystemExit(main())
