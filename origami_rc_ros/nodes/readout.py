"""``readout`` node: the linear readout z* = W^T [1 phi] and the feedback it commands.

Subscribes to the sensor creases (sensor_msgs/JointState, by name, so it runs unchanged
against a real sheet), publishes the actuation commands (std_msgs/Float64MultiArray, absolute
rest angles of input then feedback creases, the order of its read-only ``command_joints``) and
ReadoutOutput.  Training mode: commands follow the TeacherSignal of the task node (teacher
forcing, with the same teacher noise as the in-process training), states are collected, and
the SolveReadout service fits the weights and switches to the closed loop.  With
``weights_file`` it starts in the closed loop.

Real time (``realtime``): the plant does not wait, so the solve does not stop the commands:
SolveReadout is answered at once, the fit runs in a worker process (at idle priority; a
thread would hold the interpreter lock from the node's loop) once the fit window's samples
are in, and teacher forcing goes on meanwhile; the weights take over from the first
closed-loop command that follows.  A fit still running when the closed
loop should begin holds the plant on the last command, and the outputs of those steps say
``closed_loop`` false, which makes the task's score invalid.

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
import multiprocessing
import os
import time
from collections import deque
from multiprocessing.pool import AsyncResult, Pool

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
from ..physics.errors import OrigamiError, ParameterError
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
from .realtime import idle_priority

__all__ = ['ReadoutNode', 'check_solve_request', 'check_teacher', 'fit_weights',
           'fit_worker_init', 'main']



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
            if crawler.symmetric:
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
        # the training's samples and targets by step, until the solve
        rows = self.train_steps + 1 if self.weights is None else 0
        self.samples = StepRows(len(self.layout.sensor_ids), rows)
        self.targets = StepRows(n_out, rows)
        self.teacher: dict[int, TeacherSignal] = {}
        self.teacher_last = -1         # the newest teacher signal's step (they come in order)
        self.recent: dict[int, np.ndarray] = {}      # the last delay_steps + 1 samples
        self.first_sample: np.ndarray | None = None
        self.last_k = -1
        self.refused = 0               # messages refused (ReadoutOutput.refused_messages)
        self.z_last = np.zeros(n_out)
        self.last_u: np.ndarray | None = None      # the last input given (real time: held)
        self.next_command = 0
        self.closed_from: int | None = None         # the first closed-loop command
        self.started = False
        self.finished = False          # set when the run is done: the spin loop ends
        self.start_armed = False
        # real time: the solve asked for (w0, w1, noise, ridge), waiting for its samples; the
        # fit running in the worker; the open-loop outputs of the samples before it finished
        self.pending_solve: tuple[int, int, float, float] | None = None
        self.waiting_targets = False
        self.fit_future: AsyncResult | None = None
        self.fit_window: tuple[int, int] = (0, 0)
        self.fit_pool: Pool | None = None
        if self.realtime and self.weights is None and self.use_teacher:
            # started now (a fresh interpreter: forking a process that runs DDS threads is
            # unsafe), so that its imports do not compete with the plant at the solve
            self.fit_pool = multiprocessing.get_context('spawn').Pool(
                1, initializer=fit_worker_init)
            self.fit_pool.apply(os.getpid)
        self.backlog: deque[tuple[int, np.ndarray]] = deque()

    def wire(self) -> None:
        """Publishers, subscriptions and the solve service."""
        hardware = self.interface == 'ros2_control'
        # ros2_control: joint_state_broadcaster publishes and forward_command_controller
        # subscribes with rclcpp::SystemDefaultsQoS (volatile: a transient-local reader would
        # not match the broadcaster)
        self.pub_cmd = self.create_publisher(Float64MultiArray, TOPICS['commands'],
                                             QOS_ROS2_CONTROL if hardware else QOS_LOCKSTEP)
        # real time: the plant does not wait, so neither may the commands nor the outputs
        # (common.AckGate: waiting for a reader's acknowledgement held the loop for seconds);
        # the outputs after a real-time solve (a burst of the seconds the fit took) stay
        # within the 10 s queue, and an output lost all the same is missing from the score
        self.pub_out = self.create_publisher(ReadoutOutput, TOPICS['readout'],
                                             QOS_REALTIME if self.realtime else QOS_LOCKSTEP)
        self.gate = AckGate(self, every=0 if self.realtime else ACK_EVERY)
        # the two inputs of every command are read by the node's own loop (run): waiting on
        # the readers, not on the executor, took a fifth off each lockstep step
        # (docs/BENCHMARKS.md, "Lockstep at the DDS ceiling"); the executor runs the rest
        self.sample_reader = SequencedReader(
            self, JointState, TOPICS['joint_states'], QOS_ROS2_CONTROL if hardware else
            QOS_REALTIME if self.realtime else QOS_LOCKSTEP)
        self.teacher_reader = SequencedReader(self, TeacherSignal, TOPICS['teacher'],
                                              QOS_REALTIME if self.realtime else QOS_LOCKSTEP,
                                              raw=False)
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
            if self.realtime:
                self.poll_solve()
            if self.take_inputs() == 0:
                if self.backlog:      # a few at a time: each publish takes about 60 us
                    self.publish_backlog(5)
                else:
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
        if self.fit_pool is not None:
            # killed, not joined: at idle priority on a busy machine the worker may not get the
            # core to finish a fit or read a sentinel, and the node's exit would wait for it
            self.fit_pool.terminate()
            self.fit_pool = None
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
        self.teacher_last = max(self.teacher_last, k)
        if msg.step >= 1 and len(msg.teacher) and self.weights is None:
            self.targets.put(k - 1, msg.teacher)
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
            self.samples.put(k, phi)
            self.try_command()
            return
        self.z_last = self.res.output(self.weights, self.state(k, phi))
        # the command first: the plant waits for it, the output's readers do not
        self.try_command()
        self.publish_output(k, self.z_last * self.scale, self.feeds_back(k))

    def on_solve(self, request: SolveReadout.Request, response: SolveReadout.Response):
        why = check_solve_request(request.washout_s, request.fit_s, request.ridge, request.noise)
        if why is None and (self.weights is not None or self.pending_solve is not None
                            or self.fit_future is not None):
            why = 'the readout is solved already (or being solved)'
        if why is not None:               # refused, not a crash: the node keeps its state
            response.success = False
            response.message = why
            self.get_logger().warn(f'SolveReadout refused: {why}')
            return response
        dt = self.res.dt
        w0, w1 = (int(round(request.washout_s / dt)),
                  int(round((request.washout_s + request.fit_s) / dt)))
        noise = request.noise if request.noise >= 0 else self.state_noise
        ridge = max(request.ridge, 0.0)
        if self.realtime:
            # the plant does not wait for the fit: it runs in the worker (poll_solve)
            self.pending_solve = (w0, w1, noise, ridge)
            response.success = True
            response.n_samples = w1 - w0
            response.message = ('solving in the background (real time): teacher forcing goes '
                                'on, the closed loop follows the fit')
            return response
        missing = self.missing_for_fit(w0, w1)
        if w1 <= w0 or len(missing):
            response.success = False
            response.message = (f'{len(missing)} of {max(w1 - w0, 0)} samples/targets missing '
                                'for the fit')
            return response
        states, targets = self.fit_data(w0, w1)
        weights, train_mse = fit_weights(states, targets, noise, ridge, self.rng,
                                         self.mirror_strip, self.scale)
        self.install(weights, w1, train_mse)
        response.train_mse = train_mse.tolist()
        response.n_samples = w1 - w0
        response.success = True
        response.message = 'readout solved; closed loop from the next command on'
        return response

    def poll_solve(self) -> None:
        """Real time: starts the fit once its window's samples are in, installs the weights
        once it is done (both in the node's loop, so the weights change between commands)."""
        if self.pending_solve is not None and self.last_k >= self.pending_solve[1] - 1:
            w0, w1, noise, ridge = self.pending_solve
            # target w1 - 1 comes with teacher signal w1: before it, the samples in (they are
            # checked once: a sample that is not in by now never comes), the fit waits for the
            # task node's late teacher signals (a busy machine); they come in order, so a
            # target is lost only once a later signal has come
            if self.teacher_last < w1 and (
                    self.waiting_targets or not len(self.missing_for_fit(w0, w1, targets=False))):
                if not self.waiting_targets:
                    self.waiting_targets = True
                    self.get_logger().warn(
                        f'the fit waits for {len(self.missing_for_fit(w0, w1))} targets of the '
                        f'fit window [{w0}, {w1}): the teacher signals are behind the plant '
                        f'(the newest is for step {self.teacher_last}, the plant at step '
                        f'{self.last_k})')
                return
            self.pending_solve = None
            missing = self.missing_for_fit(w0, w1)
            if len(missing):
                raise OrigamiError(f'readout: {len(missing)} of {w1 - w0} samples/targets of the '
                                   f'fit window [{w0}, {w1}) never arrived (first: step '
                                   f'{missing[0]}); the readout cannot be solved')
            states, targets = self.fit_data(w0, w1)
            self.fit_window = (w0, w1)
            self.fit_future = self.fit_pool.apply_async(
                fit_weights, (states, targets, noise, ridge, self.rng, self.mirror_strip,
                              self.scale))
            self.get_logger().info(f'fitting the readout on {w1 - w0} samples in the '
                                   f'background from step {self.last_k}')
        if self.fit_future is not None and self.fit_future.ready():
            weights, train_mse = self.fit_future.get()        # a failed fit ends the node
            self.fit_future = None
            self.install(weights, self.fit_window[1], train_mse)

    def missing_for_fit(self, w0: int, w1: int, targets: bool = True) -> np.ndarray:
        """The steps of the fit window [w0, w1) without their sample, delayed sample or
        (with ``targets``) target."""
        ks = np.arange(w0, w1)
        need = ~self.samples.has(ks)
        if targets:
            need |= ~self.targets.has(ks)
        if self.delay_steps:
            need |= ~self.samples.has(np.maximum(ks - self.delay_steps, 0))
        return ks[need]

    def training_states(self, ks: np.ndarray) -> np.ndarray:
        """The readout states of training samples ks (rows of ``state``)."""
        phi = self.samples.rows[ks]
        if not self.delay_steps:
            return phi
        # the run's first sample stands for the ones before it (as ``state``)
        return np.hstack([phi, self.samples.rows[np.maximum(ks - self.delay_steps, 0)]])

    def fit_data(self, w0: int, w1: int) -> tuple[np.ndarray, np.ndarray]:
        """The readout states and (unscaled) targets of the fit window [w0, w1)."""
        ks = np.arange(w0, w1)
        return self.training_states(ks), self.targets.rows[w0:w1] / self.scale

    def install(self, weights: np.ndarray, w1: int, train_mse: np.ndarray) -> None:
        """The closed loop from the next command on; the open-loop outputs of the samples that
        came after the fit window (up to the test span: at once in lockstep, where the gate
        keeps them within the topic's history for a slow reader such as a recorder; a few at
        a time between the inputs in real time)."""
        self.weights = weights
        last = self.training_states(np.array([self.last_k]))[0]
        self.z_last = self.res.output(weights, last)
        after = np.flatnonzero(self.samples.has(np.arange(w1, self.last_k + 1))) + w1
        if len(after):       # one at a time, as in process (a matrix product rounds otherwise)
            self.backlog.extend((k, self.res.output(weights, x) * self.scale)
                                for k, x in zip(after.tolist(), self.training_states(after)))
        if not self.realtime:
            self.publish_backlog(len(self.backlog))
        # training data is not needed (nor kept) after the solve
        self.samples = self.targets = StepRows(0, 0)
        if self.weights_out:
            Readout(weights=weights, layout=self.layout.to_dict(), design=self.design,
                    task='readout_node', meta={'settings': {**self.settings, 'dt': self.res.dt}},
                    delay_steps=self.delay_steps).save(self.weights_out)
        self.get_logger().info(f'solved readout on the samples up to step {w1 - 1}, '
                               f'train MSE {train_mse.tolist()}; the last sample is '
                               f'{self.last_k}')

    def publish_backlog(self, n: int) -> None:
        for _ in range(min(n, len(self.backlog))):
            k, z = self.backlog.popleft()
            self.publish_output(k, z, False)

    # -- logic
    def state(self, k: int, phi: np.ndarray) -> np.ndarray:
        """The readout's state of sample k: phi_k, or with a delay d [phi_k, phi_(k-d)] (the
        run's first sample standing for the ones before it), as crawler.gait.delayed_states
        in process."""
        if not self.delay_steps:
            return phi
        j = k - self.delay_steps
        past = (self.first_sample if j < 0 else
                self.recent[j] if j in self.recent else self.samples.rows[j])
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
            closing = sig.phase == TeacherSignal.CLOSED_LOOP if sig is not None \
                else k >= self.train_steps
            # real time, in the closed loop: the controller does not wait for a late signal of
            # the task node (its input is held, as hardware would hold it); a teacher-forced
            # command needs its teacher
            late_ok = self.realtime and self.weights is not None and closing
            if self.use_teacher and sig is None and not late_ok:
                return
            if self.weights is None and self.use_teacher and closing:
                # real time: the fit is still running when the closed loop should begin (in
                # lockstep the task waits for the solve): the plant holds the last command
                return
            closed = self.weights is not None and (closing or not self.use_teacher)
            if closed and self.closed_from is None:
                self.closed_from = k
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

    def feeds_back(self, k: int) -> bool:
        """Output k (of sample k) drives command k + 1: is that command a closed-loop one?"""
        return len(self.layout.feedback_ids) > 0 and self.closed_from is not None \
            and k + 1 >= self.closed_from

    def publish_output(self, k: int, z: np.ndarray, closed: bool) -> None:
        # stamped with the sample's sim time; from the CDR template (nodes/raw.py)
        self.gate.publish(self.pub_out, self.raw_output.serialize(
            stamp_parts((k + 0.5) * self.res.dt), int(k), z, math.nan, closed, self.refused))


class StepRows:
    """Rows by step index (the training's samples or targets), growing as steps come, with
    which steps are present: one array row a step rather than a dict entry, and the fit
    window one slice rather than a stack of its steps."""

    def __init__(self, width: int, capacity: int) -> None:
        self.rows = np.zeros((capacity, width))
        self.present = np.zeros(capacity, dtype=bool)

    def put(self, k: int, row) -> None:
        if k >= len(self.present):
            grow = max(2 * len(self.present), k + 1) - len(self.present)
            self.rows = np.vstack([self.rows, np.zeros((grow, self.rows.shape[1]))])
            self.present = np.concatenate([self.present, np.zeros(grow, dtype=bool)])
        self.rows[k] = row
        self.present[k] = True

    def has(self, ks: np.ndarray) -> np.ndarray:
        inside = (ks >= 0) & (ks < len(self.present))
        out = np.zeros(len(ks), dtype=bool)
        out[inside] = self.present[ks[inside]]
        return out


def fit_worker_init() -> None:
    """The real-time fit's worker: idle priority, and BLAS on every core (the nodes run with
    one BLAS thread; at idle priority the fit may take every spare moment of both cores)."""
    idle_priority()
    from threadpoolctl import threadpool_limits
    threadpool_limits(os.cpu_count() or 1)


def fit_weights(states: np.ndarray, targets: np.ndarray, noise: float, ridge: float,
                rng: np.random.Generator, mirror_strip: int, scale: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """The readout's weights and their training MSE, as the in-process training fits them
    (the same random stream; a mirror-symmetric crawler's weights made symmetric as
    train_gait does)."""
    weights = fit_readout(states, targets, noise=noise, ridge=ridge, rng=rng)
    if mirror_strip:
        from ..crawler.gait import mirror_symmetric
        weights = mirror_symmetric(weights, mirror_strip)
    fitted = weights[0] + states @ weights[1:]
    return weights, mse(targets, fitted) * scale ** 2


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
