"""The worked example: a task of its own frames, taught, trained and reproduced over DDS.

``make example-place`` (``python -m tp_gmm_examples.example_place``) is the operator of the
three-frame approach-and-place task (:mod:`tp_gmm_core.tasks.approach_place`), configured
entirely by ``config/place/place_task.yaml``: its frames (robot base, object on
``/fixture/pose``, target on ``/target/pose``), the arm's ``/arm/tool_pose`` and
``/arm/impedance_command``. By default on the **simulated WAM** (``--driver sim``: the
``wam_sim`` process in its place scene, :mod:`tp_gmm_examples.example_place_sim`); with
``--driver standin`` this process stands in for the arm's driver and the trackers instead.
Steps, each node its own process over DDS on a free ``ROS_DOMAIN_ID``:

1. starts ``wam_sim`` (scene ``place``, its topics remapped to the file's), the real
   ``demo_recorder``, ``trainer`` and ``reproducer`` with that file;
2. records one bag per demonstration between ``/demo_recorder/start`` and ``/stop``: on the
   simulator, the simulated teacher demonstrates in teach mode (``/wam_sim/teach``: the
   gravity-compensated arm pushed and turned at the tool, grasping the object and placing
   it on the target), the simulator publishing the tool poses (500 Hz) and the fixture and
   target frames (15 Hz) as the driver and trackers would; with the stand-in, each
   :func:`approach_place_demo` is published as they would (tool 100 Hz, frames 15 Hz);
3. calls ``/trainer/train`` (a PoseTPGMM: the tool orientation is learned) and checks the
   model it publishes (its frames, its dimensions);
4. for new situations (beyond the demonstrated ones) calls ``/reproducer/start``, the arm
   following the commands (the simulated WAM's impedance control, or the stand-in's
   first-order lag, :class:`FollowerDriver`), while the target (and once the object) **moves
   during the movement**; records every command and, on the simulator, every **measured**
   tool pose and where the object ended up;
5. writes ``results/example_place.png`` and ``results/example_place.json``: errors against the
   nominal motion for the final frames (:mod:`tp_gmm_examples.example_place_report` defines
   it), and exits non-zero with a one-line reason per failed step.
"""
from __future__ import annotations

import argparse
import math
import re
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

import tp_gmm_nodes
from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks.approach_place import (
    PlaceDemonstration,
    PlaceSituation,
    TablePose,
    approach_place_demo,
    demonstration_place_situations,
)
from tp_gmm_nodes.launching import ProcessGroup, node_command, ros_environment

from .example_place_report import (
    LATE_TICK_PERIODS,
    CaseMetrics,
    PlaceCase,
    PlaceTaskConfig,
    Reproduction,
    evaluate,
    example_cases,
    goals,
    metrics_line,
    movement_times,
    nominal_motion,
    write_results,
)
from .example_place_sim import DEMO_DURATION, SimulatedCell, real_time_factor, wam_sim_command
from .node_operator import NodeOperator, StepFailed

__all__ = ['DEFAULT_CONFIG', 'DRIVERS', 'FollowerDriver', 'Outcome', 'PlaceExample',
           'StepFailed', 'Trackers', 'main', 'parse_args', 'run']

# The task file is the nodes' (trainer and reproducer parameters): it stays in their package.
DEFAULT_CONFIG = (Path(tp_gmm_nodes.__file__).resolve().parents[1] / 'config' / 'place'
                  / 'place_task.yaml')
"""The task's parameters file in the source tree (a colcon install has it under
``share/tp_gmm_nodes/config/place/``: pass ``--config``)."""
TRACKER_RATE = 15.0     # Hz of the object and target poses, as a camera-based tracker
DRIVERS = ('sim', 'standin')
"""``--driver``: the simulated WAM (``wam_sim``), or this process standing in for the driver."""
DRIVER_RATE = 100.0     # Hz of the tool poses
_PRODUCTS = '/tp_gmm/products'
_NODES = ('demo_recorder', 'trainer', 'reproducer', 'live_view')   # the processes, each configured


def _driver_qos() -> Any:
    """Reliable, keep all: a demonstration published faster than real time waits for the
    recorder instead of overwriting what it has not acknowledged yet (keep-last would), with
    one wait for the acknowledgements at its end (each wait can take a heartbeat period)."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)

_STATUS = '/reproducer/status'
_MODEL = '/tp_gmm/model'


def _log(text: str) -> None:
    print(f'[example-place {time.strftime("%H:%M:%S")}] {text}', flush=True)


def _stamp(seconds: float) -> Any:
    from builtin_interfaces.msg import Time
    sec = math.floor(seconds)
    return Time(sec=int(sec), nanosec=min(int(round((seconds - sec) * 1e9)), 999_999_999))


class FollowerDriver:
    """Stands in for the arm's driver: publishes the tool pose at :data:`DRIVER_RATE` Hz
    (stamped, in ``base_frame``) while following the commanded attractor and orientation as
    a first-order lag of time constant ``tau`` (s), and keeps every command it receives
    (``commands``: rows ``[sent (s, system clock), x, y, z, qx, qy, qz, qw]``)."""

    def __init__(self, client: Any, config: PlaceTaskConfig, *, tau: float = 0.05) -> None:
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import Float64MultiArray

        from tp_gmm_nodes.ros_client import RELIABLE
        self.client, self.base_frame, self.tau = client, config.base_frame, tau
        self.pub = client.publisher(config.tool_topic, PoseStamped, _driver_qos())
        client.node.create_subscription(Float64MultiArray, config.command_topic,
                                        self._on_command, RELIABLE)
        self.lock = threading.Lock()
        self.x = np.zeros(3)
        self.q = np.array([0.0, 0.0, 0.0, 1.0])
        self.target: tuple[np.ndarray, np.ndarray] | None = None
        self.commands: list[list[float]] = []
        self.following = False
        self._running = True
        self.thread = threading.Thread(target=self._run, name='driver', daemon=True)
        self.thread.start()

    def _on_command(self, msg: Any, info: Any) -> None:
        from tp_gmm_runtime.messages import decode_impedance
        try:
            cmd = decode_impedance(msg)
        except ValueError as exc:
            _log(f'driver: ignored a malformed command ({exc})')
            return
        q = cmd.quaternion / np.linalg.norm(cmd.quaternion)
        with self.lock:
            self.target = (cmd.position.copy(), q)
            if self.following:
                self.commands.append([info['source_timestamp'] * 1e-9, *cmd.position, *q])

    def follow_from(self, x: np.ndarray, q: np.ndarray) -> None:
        """Put the tool at ``x``, ``q``, forget earlier commands, publish and follow from now."""
        with self.lock:
            self.x, self.q = np.array(x, float), np.array(q, float)
            self.target, self.commands = None, []
            self.following = True

    def idle(self) -> list[list[float]]:
        """Stop publishing; returns the commands received since :meth:`follow_from`."""
        with self.lock:
            self.following = False
            return list(self.commands)

    def _run(self) -> None:
        from tp_gmm_runtime.messages import arrays_to_pose
        period, last = 1.0 / DRIVER_RATE, time.monotonic()
        while self._running:
            time.sleep(period)
            now = time.monotonic()
            alpha = 1.0 - math.exp(-(now - last) / self.tau)
            last = now
            with self.lock:
                if not self.following:
                    continue
                if self.target is not None:
                    self.x = self.x + alpha * (self.target[0] - self.x)
                    self.q = quat.exp_map(self.q, alpha * quat.log_map(self.q, self.target[1]))
                x, q = self.x.copy(), self.q.copy()
            self.pub.publish(arrays_to_pose(x, q, self.base_frame, _stamp(time.time())))

    def stop(self) -> None:
        self._running = False
        self.thread.join(2.0)


class Trackers:
    """Stands in for the object and target trackers: publishes each frame's current pose at
    :data:`TRACKER_RATE` Hz (stamped) while ``live``; :meth:`set` moves a frame."""

    def __init__(self, client: Any, config: PlaceTaskConfig) -> None:
        from geometry_msgs.msg import PoseStamped
        self.base_frame = config.base_frame
        self.pubs = {'object': client.publisher(config.object_frame.topic, PoseStamped,
                                                _driver_qos()),
                     'target': client.publisher(config.target_frame.topic, PoseStamped,
                                                _driver_qos())}
        self.poses: dict[str, TablePose] = {}
        self.lock = threading.Lock()
        self._running = True
        self.thread = threading.Thread(target=self._run, name='trackers', daemon=True)
        self.thread.start()

    def message(self, pose: TablePose, stamp: float) -> Any:
        from tp_gmm_runtime.messages import arrays_to_pose
        return arrays_to_pose(pose.position, pose.quaternion, self.base_frame, _stamp(stamp))

    def set(self, frame: str, pose: TablePose | None) -> None:
        """Publish ``pose`` for ``frame`` from now on (None: that tracker falls silent)."""
        with self.lock:
            if pose is None:
                self.poses.pop(frame, None)
                return
            self.poses[frame] = pose
        self.pubs[frame].publish(self.message(pose, time.time()))

    def _run(self) -> None:
        while self._running:
            time.sleep(1.0 / TRACKER_RATE)
            with self.lock:
                poses = dict(self.poses)
            for frame, pose in poses.items():
                self.pubs[frame].publish(self.message(pose, time.time()))

    def stop(self) -> None:
        self._running = False
        self.thread.join(2.0)


class PlaceExample(NodeOperator):
    """The node processes, the stand-ins for the driver and the trackers, and the steps.

    Parameters
    ----------
    config : PlaceTaskConfig
        The task's parameters file, given to every node.
    root : path
        ``data_root`` of the nodes (bags, model and results are below it).
    bag_dir, model_path : path
        Relative to ``root``: where the recorder writes and the trainer reads the bags, where
        the trainer writes the model.
    log_dir : path
        One log per node.
    domain : int, optional
        ``ROS_DOMAIN_ID``; default a free one in 101-200.
    """

    call_timeout = 60.0

    def __init__(self, config: PlaceTaskConfig, root: Path, bag_dir: Path, model_path: Path,
                 log_dir: Path, domain: int | None = None, *, driver: str = 'sim',
                 seed: int = 0, gui: bool = False) -> None:
        self.config, self.root = config, Path(root).resolve()
        self.bag_dir, self.model_path = Path(bag_dir), Path(model_path)
        self.simulated, self.seed, self.gui = driver == 'sim', seed, gui
        self.take_domain(domain)
        self.group = ProcessGroup(ros_environment(self.domain, log_dir=log_dir / 'ros_log'),
                                  log_dir)
        self.client: Any = None
        self.driver: Any = None       # FollowerDriver, or the simulator's SimDriver
        self.trackers: Any = None     # Trackers, or the simulator's SimFrames
        self.cell: SimulatedCell | None = None

    # ------------------------------------------------------------------ processes
    def node_params(self, node: str) -> dict[str, Any]:
        """What the example sets on top of the parameters file: where the data goes."""
        common = {'data_root': str(self.root), 'bag_dir': str(self.bag_dir)}
        # On the simulator the movement runs on its clock: if the simulation falls behind real
        # time on a loaded host, the attractor slows down with it instead of running away.
        return {'demo_recorder': common,
                'trainer': {**common, 'output_path': str(self.model_path)},
                'reproducer': {'use_sim_time': True} if self.simulated else {},
                'live_view': {'data_root': str(self.root), 'mcap_path': str(self.scene_path)},
                }[node]

    @property
    def scene_path(self) -> Path:
        """The live view's mcap, next to the model and the pictures (relative to the root)."""
        return self.model_path.with_name('example_place_scene.mcap')

    def params_file(self) -> Path:
        """The task's parameters file with :meth:`node_params` set in each node's section,
        written next to the logs (rcl lets a parameters file override ``-p`` values)."""
        import yaml
        raw = yaml.safe_load(self.config.path.read_text())
        for node in _NODES:
            section = raw.setdefault(node, {}).setdefault('ros__parameters', {})
            section.update(self.node_params(node))
        path = self.group.log_dir / f'params_{self.config.path.name}'
        path.write_text(f'# {self.config.path} with where this run keeps its data\n'
                        + yaml.safe_dump(raw, sort_keys=False))
        return path

    def start(self) -> None:
        params = str(self.params_file())
        if self.simulated:
            sim = self.group.start('wam_sim', wam_sim_command(self.config, seed=self.seed,
                                                              gui=self.gui), cwd=self.root)
            self.wait('the simulator to start', lambda: 'wam_sim ready' in sim.output(), 120)
        for node in _NODES:
            cmd = node_command(f'tp_gmm_nodes.{node}', extra_args=['--ros-args',
                                                                    '--params-file', params])
            self.group.start(node, cmd, cwd=self.root)
        _log(f'started {"wam_sim (scene place), " if self.simulated else ""}'
             f'{", ".join(_NODES)} with {self.config.path.name}, each its own process '
             f'(ROS_DOMAIN_ID={self.domain}, logs in {self.group.log_dir})')

    def connect(self) -> None:
        from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

        from tp_gmm_nodes.ros_client import LATCHED
        from tp_gmm_runtime.qos import COLLECT_LATCHED
        self.open_client('example_place_operator')
        if self.simulated:
            self.cell = SimulatedCell(self.client, self.config, self.call, self.wait)
            self.driver, self.trackers = self.cell.driver, self.cell.trackers
        else:
            self.driver = FollowerDriver(self.client, self.config)
            self.trackers = Trackers(self.client, self.config)
        self.products = self.client.collect(_PRODUCTS, Float64MultiArray, COLLECT_LATCHED)
        self.status = self.client.collect(_STATUS, String, LATCHED)
        self.models = self.client.collect(_MODEL, UInt8MultiArray, LATCHED)

    def stop(self) -> bool:
        """Stop the stand-ins, the client and every node; False if a node did not exit 0."""
        for part in (self.driver, self.trackers):
            if part is not None:
                part.stop()
        return self.stop_nodes()

    def log(self, text: str) -> None:
        _log(text)

    # ---------------------------------------------------------------------- steps
    def wait_recorder(self) -> None:
        topics = self.config.recorded_topics
        recorder = self.group.nodes['demo_recorder']
        self.wait(f'the recorder to subscribe to {", ".join(topics)}',
                  lambda: all(f'subscribed to {t} ' in recorder.output() for t in topics), 60)

    def replay(self, demo: PlaceDemonstration, speed: float) -> None:
        """Publish ``demo`` as the driver and the trackers would, stamped from now on:
        ``speed`` 1 paces it in real time, 0 publishes as fast as the recorder acknowledges."""
        from rclpy.duration import Duration

        from tp_gmm_runtime.messages import arrays_to_pose
        assert self.driver is not None and self.trackers is not None
        base, wall0 = time.time(), time.monotonic()
        frames = {'object': demo.situation.obj, 'target': demo.situation.target}
        pubs = [self.driver.pub, *self.trackers.pubs.values()]
        next_frames = 0.0
        for t, x, q in zip(demo.t, demo.x, demo.q):
            if t >= next_frames:          # the trackers' poses, from before the first tool pose
                for frame, pose in frames.items():
                    self.trackers.pubs[frame].publish(self.trackers.message(pose, base + t))
                next_frames += 1.0 / TRACKER_RATE
            self.driver.pub.publish(arrays_to_pose(x, q, self.config.base_frame,
                                                   _stamp(base + t)))
            if speed > 0:
                time.sleep(max(0.0, wall0 + t / speed - time.monotonic()))
        for pub in pubs:
            if not pub.wait_for_all_acked(Duration(seconds=60)):
                raise StepFailed(f'recording: {pub.topic_name} was not acknowledged within 60 s')

    def record(self, demos: Sequence[PlaceDemonstration], speed: float) -> list[str]:
        """One bag per demonstration between the recorder's start and stop; the answers."""
        assert self.driver is not None and self.trackers is not None
        self.driver.idle()
        for frame in ('object', 'target'):
            self.trackers.set(frame, None)
        answers = []
        for i, demo in enumerate(demos, start=1):
            started = self.call('/demo_recorder/start')
            self.replay(demo, speed)
            answer = self.call('/demo_recorder/stop')
            expected = f'{self.config.tool_topic}: {len(demo.t)} at'
            if expected not in answer:
                raise StepFailed(f'recording demonstration {i}: the bag does not hold the '
                                 f'{len(demo.t)} tool poses sent ({answer})')
            _log(f'  demonstration {i}/{len(demos)}: {self._situation_text(demo.situation)}; '
                 f'{started.split(":")[0]}; {answer}')
            answers.append(answer)
        return answers

    def teach(self, situations: Sequence[PlaceSituation]) -> list[PlaceDemonstration]:
        """On the simulator: one bag per situation, the simulated teacher demonstrating in
        teach mode; the demonstrations as measured (the tool poses the bags hold)."""
        assert self.cell is not None
        demos = []
        for i, s in enumerate(situations, start=1):
            started, answer, demo = self.cell.teach(s)
            found = re.search(rf'{re.escape(self.config.tool_topic)}: (\d+) at', answer)
            if found is None or int(found.group(1)) < len(demo.t):
                raise StepFailed(f'recording demonstration {i}: the bag does not hold the '
                                 f'{len(demo.t)} tool poses the simulator published ({answer})')
            _log(f'  demonstration {i}/{len(situations)}: {self._situation_text(s)}; '
                 f'{started.split(":")[0]}; {answer}')
            demos.append(demo)
        return demos

    @staticmethod
    def _situation_text(s: PlaceSituation) -> str:
        return (f'object at ({s.obj.x:.2f}, {s.obj.y:.2f}) m {math.degrees(s.obj.yaw):.0f} deg, '
                f'target at ({s.target.x:.2f}, {s.target.y:.2f}) m '
                f'{math.degrees(s.target.yaw):.0f} deg')

    def train(self) -> tuple[str, dict[str, Any]]:
        """Call ``/trainer/train``, check the published model; its answer and header."""
        from tp_gmm_core import read_header
        from tp_gmm_nodes.task_layout import TaskLayout
        models_before = len(self.models)
        answer = self.call('/trainer/train', timeout=900)
        self.wait('the trained model on /tp_gmm/model', lambda: len(self.models) > models_before,
                  60)
        header = read_header(bytes(self.models.last.data))
        try:
            layout = TaskLayout.from_header(header.get('training'), int(header['n_dims']))
        except (KeyError, ValueError) as exc:
            raise StepFailed(f'training: the published model has no usable task layout ({exc})'
                             ) from None
        names = [f.name for f in self.config.frames]
        if [f.name for f in layout.frames] != names or not layout.learns_orientation:
            raise StepFailed(f'training: the model is a {header["model_type"]} for frames '
                             f'{[f.name for f in layout.frames]} and dimensions '
                             f'{list(layout.dims)}, expected frames {names} with the tool '
                             'orientation learned (learn_orientation: true)')
        return answer, header

    def start_movement(self, timeout: float = 20.0) -> str:
        """``/reproducer/start``, asked again while it has not heard the driver or every frame
        yet (right after they appear); its answer."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.call('/reproducer/start')
            except StepFailed as exc:
                waiting = any(w in str(exc) for w in ('silent', 'no valid', 'not received'))
                if not waiting or time.monotonic() > deadline:
                    raise
            time.sleep(0.2)

    def reproduce(self, case: PlaceCase, timeout: float = 120.0) -> Reproduction:
        """Set the case's frames, start the movement, move the frames on time, record it."""
        assert self.driver is not None and self.trackers is not None
        self.wait('the reproducer to load the model', self._model_loaded, 60)
        x0, q0 = nominal_motion(case.situation, np.zeros(1), 1.0)     # where every demo starts
        n_products = len(self.products)
        if self.cell is not None:      # the arm home, fixture (with the object) and target set
            self.cell.place(case.situation)
        else:
            for frame, pose in (('object', case.situation.obj),
                                ('target', case.situation.target)):
                self.trackers.set(frame, pose)
        self.driver.follow_from(x0[0], q0[0])
        # Object and target arrive on two topics: products for the first, then for both.
        self.wait('the products for the new frames', lambda: len(self.products) > n_products
                  and time.monotonic() - self.products.times[-1] > 2.0 / TRACKER_RATE, 60)
        n_status = len(self.status)
        answer = self.start_movement()
        found = re.search(r'started: ([0-9.]+) s movement', answer)
        if found is None:
            raise StepFailed(f'/reproducer/start answered without a duration: {answer}')
        duration = float(found.group(1))
        moved_at, move_clock = self._move_frames(case, duration, n_status, timeout)
        final = self.status.messages[-1].data
        if final != 'done':
            raise StepFailed(f'the movement ended with status {final!r}')
        self._wait_commands_quiet()
        commands = np.array(self.driver.idle(), dtype=float).reshape(-1, 8)
        if len(commands) < 2:
            raise StepFailed(f'{len(commands)} impedance commands received on '
                             f'{self.config.command_topic}')
        if self.cell is not None:     # the reproducer's clock is the simulator's
            t = self.cell.driver.simulated_times(commands[:, 0])
            t = t - t[0]
        else:
            t = movement_times(commands[:, 0], self.config.control_rate)
        rep = Reproduction(case, t * (duration / t[-1]), commands[:, 1:4], commands[:, 4:8],
                           x0[0], duration, float(commands[-1, 0] - commands[0, 0]),
                           float(t[-1]), moved_at, self._products_after(move_clock))
        if self.cell is not None:
            self._measured(rep, commands[:, 0])
        return rep

    def _measured(self, rep: Reproduction, sent: np.ndarray) -> None:
        """The simulator's measurements into ``rep``: the tool poses published while the
        commands were (on the commands' movement time), where the tool was at the first
        command, and the object's pose once it settled, with the gripper's state."""
        assert self.cell is not None
        tool = self.cell.driver.measured()
        during = tool[(tool[:, 0] >= sent[0]) & (tool[:, 0] <= sent[-1])]
        if len(during) < 2:
            raise StepFailed(f'{len(during)} tool poses measured on {self.config.tool_topic} '
                             'during the movement')
        before = tool[tool[:, 0] <= sent[0]]
        rep.tool_start = (before[-1] if len(before) else during[0])[2:5].copy()
        start = float(self.cell.driver.simulated_times(sent[:1])[0])
        rep.measured_t = (during[:, 1] - start) * (rep.duration / rep.rebuilt_end)
        rep.measured_x, rep.measured_q = during[:, 2:5], during[:, 5:9]
        rep.real_time_factor = real_time_factor(during)
        rep.object_end = self.cell.object_pose()
        rep.gripper_end = self.cell.gripper_state()

    def _move_frames(self, case: PlaceCase, duration: float, n_status: int,
                     timeout: float) -> tuple[list[float], list[float]]:
        """Move the case's frames on time until the movement ends; the movement times and
        the clock times of the moves."""
        moves, moved_at, move_clock = list(case.moves), [], []
        deadline, progress = time.monotonic() + timeout, -1.0
        while not self._ended(n_status):
            self.check_alive()
            now = self._movement_time()
            if self.cell is not None and now is not None and now > progress:
                # On the simulator's clock a loaded host slows the movement down: the
                # deadline is for a movement that stopped advancing.
                deadline, progress = time.monotonic() + timeout, now
            if now is not None and moves and now >= moves[0].at * duration:
                move = moves.pop(0)
                self.trackers.set(move.frame, move.pose)
                moved_at.append(now)
                move_clock.append(time.monotonic())
                _log(f'  moved the {move.frame} to ({move.pose.x:.3f}, {move.pose.y:.3f}) m, '
                     f'{math.degrees(move.pose.yaw):.0f} deg at t = {now:.2f} s')
            if time.monotonic() > deadline:
                raise StepFailed(f'the movement did not end within {timeout:.0f} s' + (
                    f' of its last progress (movement time {progress:.2f} s)'
                    if self.cell is not None else ''))
            time.sleep(0.005)
        return moved_at, move_clock

    def _movement_time(self) -> float | None:
        """The movement time now, from the commands so far (None before the first); on the
        simulator, its clock since the first command."""
        assert self.driver is not None
        if self.cell is not None:
            return self.cell.driver.movement_time()
        with self.driver.lock:
            sent = np.array([c[0] for c in self.driver.commands])
        if not len(sent):
            return None
        late = min(time.time() - sent[-1], LATE_TICK_PERIODS / self.config.control_rate)
        return float(movement_times(sent, self.config.control_rate)[-1] + max(late, 0.0))

    def _model_loaded(self) -> bool:
        last = self.status.last
        return last is not None and ('model loaded' in last.data
                                     or last.data in ('done', 'stopped'))

    def _ended(self, since: int) -> bool:
        texts = [m.data for m in self.status.messages[since:]]
        return any(t in ('done', 'stopped') or t.startswith('error') for t in texts)

    def _wait_commands_quiet(self, quiet: float = 0.3) -> None:
        """Commands and statuses travel on different topics: take the last commands too."""
        assert self.driver is not None

        def settled() -> bool:
            with self.driver.lock:
                last = self.driver.commands[-1][0] if self.driver.commands else 0.0
            return time.time() - last > quiet
        self.wait('the last impedance commands', settled, 10)

    def _products_after(self, move_clock: Sequence[float]) -> list[int]:
        """Products messages received after each move (until the next one)."""
        with self.products.lock:
            times = np.array(self.products.times)
        ends = [*move_clock[1:], math.inf]
        return [int(np.sum((times > a) & (times <= b))) for a, b in zip(move_clock, ends)]


@dataclass
class Outcome:
    """What a run produced: failed steps (each ``'<step>: <why>'``), the step under way, the
    training answer and model header, the demonstrations published, the reproductions and
    their metrics."""

    failed: list[str] = field(default_factory=list)
    step: str = 'starting the nodes'
    training: str = ''
    header: dict[str, Any] = field(default_factory=dict)
    demos: list[PlaceDemonstration] = field(default_factory=list)
    reproductions: list[Reproduction] = field(default_factory=list)
    metrics: list[CaseMetrics] = field(default_factory=list)
    simulator: str = ''


def _steps(example: PlaceExample, args: argparse.Namespace, outcome: Outcome) -> None:
    rng = np.random.default_rng(args.seed)
    situations = demonstration_place_situations(rng, args.demos)
    if not example.simulated:
        outcome.demos = [approach_place_demo(s, rng=rng, rate=DRIVER_RATE) for s in situations]
    cases = example_cases(situations, args.cases, np.random.default_rng(args.seed + 1))
    example.start()
    example.connect()
    outcome.step = 'recording'
    example.wait_recorder()
    if example.simulated:
        _log(f'step 1: {args.demos} demonstrations of {DEMO_DURATION:g} s by the simulated '
             'teacher in teach mode on the simulated WAM, recorded into '
             f'{example.bag_dir}/')
        outcome.demos = example.teach(situations)
    else:
        _log(f'step 1: {args.demos} demonstrations published as the driver and the trackers '
             f'would, recorded into {example.bag_dir}/')
        example.record(outcome.demos, args.replay_speed)
    _log('step 2: training through /trainer/train')
    outcome.step = 'training'
    outcome.training, outcome.header = example.train()
    _log(f'  {outcome.training}')
    _log(f'step 3: {len(cases)} reproductions in new situations, the frames moving')
    for case in cases:
        outcome.step = f'reproducing {case.name}'
        rep = example.attempt(example.reproduce, case, failed=outcome.failed,
                              label=outcome.step, log_label=False)
        if rep is None:
            continue
        outcome.reproductions.append(rep)
        outcome.metrics.append(evaluate(rep))
        _log(f'  {case.name}: {metrics_line(outcome.metrics[-1])}')


def _attempt(example: PlaceExample, args: argparse.Namespace, outcome: Outcome) -> None:
    """The steps; a failure ends them, recorded as ``'<step>: <why>'``; the nodes stopped."""
    try:
        _steps(example, args, outcome)
    except StepFailed as exc:
        outcome.failed.append(f'{outcome.step}: {exc}')
        _log(f'FAILED {outcome.failed[-1]}')
    except KeyboardInterrupt:      # Ctrl-C: a failed step like any other, the nodes stopped
        outcome.failed.append(f'{outcome.step}: interrupted (Ctrl-C)')
        _log(f'FAILED {outcome.failed[-1]}')
    except Exception as exc:       # reported with its trace, the processes still stopped
        outcome.failed.append(f'{outcome.step}: unexpected {type(exc).__name__}: {exc}')
        _log(f'FAILED with an unexpected error:\n{traceback.format_exc()}')
    finally:
        if not example.stop():
            outcome.failed.append('stopping the nodes: one did not exit cleanly (see its log)')


def run(args: argparse.Namespace) -> Outcome:
    """Every step, then the results; failures are in ``Outcome.failed``, never raised."""
    t0 = time.monotonic()
    outcome = Outcome()
    root = Path(args.data_root).resolve()
    results = root / args.results
    log_dir = results / 'example_place_logs'
    shutil.rmtree(log_dir, ignore_errors=True)
    stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
    bag_dir = Path(args.bag_dir or f'bags/place_{stamp}')
    model = Path(args.results) / 'example_place_model.npz'
    try:
        config = PlaceTaskConfig.load(args.config)
    except ValueError as exc:
        outcome.failed.append(f'configuration: {exc}')
        _log(f'FAILED {outcome.failed[-1]}')
    else:
        example = PlaceExample(config, root, bag_dir, model, log_dir, args.domain,
                               driver=args.driver, seed=args.seed, gui=args.gui)
        _attempt(example, args, outcome)
        outcome.simulator = _simulator_summary(example)
    where = ('on the simulated WAM (wam_sim, scene place), taught by the simulated teacher in '
             'teach mode' if args.driver == 'sim' else 'over DDS against a stand-in driver')
    written = write_results(results, outcome.reproductions, outcome.metrics, outcome.demos, {
        'description': f'The three-frame approach-and-place task {where}: recorded by '
                       'demo_recorder, trained by trainer (PoseTPGMM), reproduced by '
                       'reproducer with the frames moving (tp_gmm_examples.example_place).',
        'nominal': 'approach_place_demo(final situation, variability=0): the noise-free '
                   'demonstration for the object and target where they were at the end',
        'driver': args.driver, 'config': str(args.config), 'bag_dir': str(bag_dir),
        'model': str(model), 'demonstrations': args.demos, 'seed': args.seed,
        'replay_speed': args.replay_speed, 'training': outcome.training,
        'goals': goals(outcome.metrics), 'simulator': outcome.simulator,
        'failed': outcome.failed, 'seconds': round(time.monotonic() - t0, 1)})
    _log('wrote ' + ', '.join(str(p.relative_to(root)) for p in written))
    from tp_gmm_nodes.scene_picture import report
    scene = root / model.with_name('example_place_scene.mcap')
    for line in report(scene, scene.with_name('example_place_scene_view.png'),
                       lambda p: str(Path(p).relative_to(root)),
                       title="make example-place: the live view's scene"):
        _log(line)
    return outcome


def _simulator_summary(example: PlaceExample) -> str:
    """The simulator's last line (``wam_sim: stopped after N control steps, ... K real-time
    overruns``), '' without a simulator."""
    proc = example.group.nodes.get('wam_sim')
    if proc is None:
        return ''
    found = re.findall(r'wam_sim: stopped after [^\n]*', proc.output())
    return found[-1] if found else ''


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (``--help`` lists it)."""
    parser = argparse.ArgumentParser(prog='example_place', description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', type=Path, default=DEFAULT_CONFIG,
                        help='the task\'s parameters file (default config/place/place_task.yaml)')
    parser.add_argument('--driver', choices=DRIVERS, default='sim',
                        help='sim: the simulated WAM (wam_sim, scene place, default); standin: '
                             'this process stands in for the driver and the trackers')
    parser.add_argument('--gui', action='store_true',
                        help='the PyBullet window of the simulator (needs a display)')
    parser.add_argument('--demos', type=int, default=6, help='demonstrations (default 6)')
    parser.add_argument('--cases', type=int, default=3,
                        help='new situations reproduced (default 3)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the situations (default 0)')
    parser.add_argument('--replay-speed', type=float, default=1.0, metavar='X',
                        help='standin: demonstrations published at X times real time; 0 = as '
                             'fast as the recorder acknowledges (default 1)')
    parser.add_argument('--data-root', default='.', help='data_root of the nodes (default .)')
    parser.add_argument('--bag-dir', default=None, help='default bags/place_<time>')
    parser.add_argument('--results', default='results', help='output folder (default results)')
    parser.add_argument('--domain', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one in 101-200)')
    args = parser.parse_args(argv)
    for name in ('demos', 'cases'):
        if getattr(args, name) < 1 or (name == 'demos' and args.demos < 2):
            parser.error(f'--{name} must be at least {2 if name == "demos" else 1}')
    if not (args.replay_speed >= 0 and math.isfinite(args.replay_speed)):
        parser.error('--replay-speed must be 0 or positive')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    t0 = time.monotonic()
    outcome = run(parse_args(argv))
    _report_goals(outcome)
    if outcome.failed:
        _log(f'{len(outcome.failed)} step(s) FAILED after {time.monotonic() - t0:.0f} s:')
        for line in outcome.failed:       # one line each; the log above has any details
            first, *more = line.splitlines()
            print(f'  - {first}' + (f' (+{len(more)} lines above)' if more else ''), flush=True)
        return 1
    _log(f'all steps succeeded in {time.monotonic() - t0:.0f} s')
    return 0


def _report_goals(outcome: Outcome) -> None:
    """The issue's goals against what was measured (benchmarks: printed, never a failure)."""
    g = goals(outcome.metrics)
    for name, r in g.items():
        _log(f'goal {name}: worst {r["worst"]:.4g} (goal {r["goal"]:g}): '
             f'{"met" if r["met"] else "NOT met"}')
    if outcome.simulator:
        _log(outcome.simulator)


if __name__ == '__main__':
    sys.exit(main())
