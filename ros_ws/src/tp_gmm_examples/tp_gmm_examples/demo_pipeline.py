"""The main job: teach dough rolling in the simulator, train, reproduce for unseen doughs.

Every node runs as its own process over DDS (an isolated domain, discovery on this host):
``wam_sim`` (PyBullet WAM + camera), ``dough_detector``, ``demo_recorder``, ``trainer``,
``reproducer``. This script is the operator: it places doughs, calls the services, watches
the topics, measures, and writes ``results/``:

* ``demo_metrics.json``: per reproduction the elongation score, the distance to the dough
  centre while rolling, the RMSE against the demonstration where one exists, the detection
  error, the start error (measured robot position to the first commanded attractor) and the
  largest attractor speed; and the training answer;
* ``demo_top_view.png``: demonstrations and reproductions (measured and commanded), doughs
  drawn;
* ``demo_camera_view.png``: a camera image with the detected ellipse;
* ``demo_paths.npz``: every measured path (plain arrays).

The ``reproduce`` and ``train`` subcommands write the same files with their own prefix
(``reproduce_*``, ``train_metrics.json``), so they never overwrite the demo's.

Subcommands: ``all`` (default: teach, train, reproduce), ``train`` (train from existing
bags only), ``reproduce`` (reproduce with an existing model file). ``--gui`` shows the
PyBullet window. ``--attach`` drives nodes started elsewhere (``ros2 launch``): the bags
are then read where the running recorder writes them (its ``bag_dir`` and ``data_root``
parameters, relative ones from ``--data-root``), or that step fails with the reason. Exit
status 0 only if every step succeeded.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_core.tasks import Dough
from tp_gmm_nodes.launching import ProcessGroup, node_command, ros_environment

from .node_operator import NodeOperator, StepFailed

__all__ = ['Pipeline', 'Situation', 'StepFailed', 'main', 'measured_rows', 'parse_args']

# Demonstrated doughs (inside the area x 0.50-0.66, y -0.10-0.12, yaw -35..60 deg).
TRAIN_DOUGHS = [Dough(0.55, -0.10, math.radians(20)), Dough(0.62, 0.08, math.radians(-35)),
                Dough(0.50, 0.12, math.radians(60)), Dough(0.66, -0.06, math.radians(0))]


@dataclass(frozen=True)
class Situation:
    """A dough pose of step 4, the skill reproduced for it."""

    name: str
    """Its name in the log, the metrics and the figures."""
    kind: str
    """``'demonstrated'`` (a demonstrated pose), ``'interpolation'`` or ``'extrapolation'``
    (inside or outside the demonstrated poses), ``'moving'`` (moved during the movement)."""
    dough: Dough
    """The dough when the movement starts (``wam_base``)."""
    moved_to: Dough | None = None
    """Where the dough is moved during the movement (None: it stays)."""
    move_at: float | None = None
    """When it is moved (s after the start of the movement)."""


SITUATIONS = [
    Situation('demonstrated', 'demonstrated', TRAIN_DOUGHS[0]),
    Situation('inside', 'interpolation', Dough(0.58, 0.02, math.radians(10))),
    Situation('far left, turned', 'extrapolation', Dough(0.70, 0.32, math.radians(80))),
    Situation('far right, turned', 'extrapolation', Dough(0.47, -0.33, math.radians(-75))),
    Situation('moved during the motion', 'moving', Dough(0.60, -0.04, math.radians(30)),
              moved_to=Dough(0.66, 0.08, math.radians(-20)), move_at=2.0),
]


def _show(path: Path) -> str:
    """A path relative to the working directory when it is below it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _log(text: str) -> None:
    print(f'[demo {time.strftime("%H:%M:%S")}] {text}', flush=True)


def _dough_from_pose(msg: Any) -> Dough:
    from tp_gmm_core.frames import quaternion_to_rotation
    from tp_gmm_runtime.messages import pose_to_arrays
    p, q = pose_to_arrays(msg)
    R = quaternion_to_rotation(q)
    return Dough(p[0], p[1], math.atan2(R[1, 0], R[0, 0]))


def _parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """``node.parameter=value`` options -> {node: {parameter: value}} (JSON values parsed)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        try:
            key, text = item.split('=', 1)
            node, name = key.split('.', 1)
        except ValueError:
            raise SystemExit(f'--param {item!r}: expected node.parameter=value') from None
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out.setdefault(node, {})[name] = value
    return out


class Pipeline(NodeOperator):
    """Processes, a client node, and the measurements of one run of the demo."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.root = Path(args.data_root).resolve()
        self.results = (self.root / args.results).resolve()
        self.results.mkdir(parents=True, exist_ok=True)
        stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
        self.bag_dir = Path(args.bag_dir) if args.bag_dir else Path('bags') / f'run_{stamp}'
        self.model_path = Path(args.model) if args.model else Path(args.results) / 'demo_model.npz'
        self.work = self.results / 'demo_logs'
        if self.work.exists():
            shutil.rmtree(self.work)
        # --attach: the nodes were started elsewhere (ros2 launch, docker compose), on their domain
        self.take_domain(int(os.environ.get('ROS_DOMAIN_ID', '0')) if args.attach
                         else args.domain)
        self.env = ros_environment(self.domain, log_dir=self.work / 'ros_log')
        self.group = ProcessGroup(self.env, self.work)
        self.overrides = _parse_overrides(args.param)
        self.prefix = {'all': 'demo'}.get(args.command, args.command)
        self.client: Any = None
        self.tool: list[tuple[float, float, float, float, float]] = []   # wall, stamp, x, y, z
        self.commands: list[tuple[float, float, float, float]] = []      # wall, x, y, z
        self.tool_lock = threading.Lock()
        self.recording_tool = False

    # ------------------------------------------------------------ processes
    def start(self, nodes: list[str]) -> None:
        if self.args.attach:
            _log(f'attached to the running nodes on ROS_DOMAIN_ID={self.domain} (expects '
                 f'{", ".join(nodes)})')
            return
        params = {
            'wam_sim': ('wam_sim_bridge.wam_sim', {'gui': self.args.gui}),
            'dough_detector': ('tp_gmm_nodes.dough_detector', {}),
            'demo_recorder': ('tp_gmm_nodes.demo_recorder', {'data_root': str(self.root),
                                                             'bag_dir': str(self.bag_dir)}),
            'trainer': ('tp_gmm_nodes.trainer', {'data_root': str(self.root),
                                                 'bag_dir': str(self.bag_dir),
                                                 'output_path': str(self.model_path)}),
            # The movement runs on the simulator's clock: if the simulation falls behind real time
            # on a loaded machine, the attractor slows down with it instead of running away.
            # realtime_priority: on a loaded machine its clock (the simulator's /clock) would
            # otherwise lag and catch up in bursts, which the driver sees as faster steps.
            'reproducer': ('tp_gmm_nodes.reproducer', {
                'model_path': (str(self.root / self.model_path)
                               if self.args.command == 'reproduce' else ''),
                'use_sim_time': True, 'realtime_priority': 20}),
            # The scene, live (Foxglove, Lichtblick) and into results/<prefix>_scene.mcap,
            # on the reproducer's clock (its movement time).
            'live_view': ('tp_gmm_nodes.live_view', {
                'data_root': str(self.root), 'use_sim_time': True,
                'mcap_path': str(self.results / f'{self.prefix}_scene.mcap')}),
        }
        for name in nodes:
            module, p = params[name]
            p = {**p, **self.overrides.get(name, {})}
            self.group.start(name, node_command(module, params=p), cwd=self.root)
        _log(f'started {", ".join(nodes)}, each its own process '
             f'(ROS_DOMAIN_ID={self.domain}, logs in {_show(self.work)})')

    def connect(self) -> None:
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String

        from tp_gmm_nodes.ros_client import LATCHED, RELIABLE
        self.open_client('demo_operator')
        from std_msgs.msg import Float64MultiArray
        self.client.node.create_subscription(PoseStamped, '/wam/tool_pose', self._on_tool,
                                             RELIABLE)
        self.client.node.create_subscription(Float64MultiArray, '/wam/impedance_command',
                                             self._on_command, RELIABLE)
        self.truth = self.client.collect('/dough/ground_truth', PoseStamped)
        self.detected = self.client.collect('/dough/pose', PoseStamped)
        self.dough_status = self.client.collect('/dough/status', String, LATCHED)
        self.repro_status = self.client.collect('/reproducer/status', String, LATCHED)
        from nav_msgs.msg import Path as PathMsg
        self.planned = self.client.collect('/tp_gmm/path', PathMsg, LATCHED)
        self.dough_pub = self.client.publisher('/wam_sim/dough_command', PoseStamped)

    def _on_tool(self, msg: Any, info: Any) -> None:
        if self.recording_tool:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec   # simulated time
            p = msg.pose.position
            with self.tool_lock:
                self.tool.append((1e-9 * info['source_timestamp'], stamp, p.x, p.y, p.z))

    def _on_command(self, msg: Any, info: Any) -> None:
        """A commanded attractor with the time it was published (commands carry no stamp)."""
        if self.recording_tool:
            from tp_gmm_runtime.messages import decode_impedance
            position = decode_impedance(msg).position
            with self.tool_lock:
                self.commands.append((1e-9 * info['source_timestamp'], *position))

    def recorder_bag_dir(self) -> Path:
        """Where the running recorder writes its bags: its ``bag_dir`` under its ``data_root``.

        Relative paths are taken from ``--data-root`` (run the demo where the nodes run).

        Raises
        ------
        StepFailed
            If the recorder does not answer or its parameters say no folder.
        """
        from rcl_interfaces.srv import GetParameters
        request = GetParameters.Request(names=['bag_dir', 'data_root'])
        try:
            answer = self.client.call(GetParameters, '/demo_recorder/get_parameters', request,
                                      timeout=self.args.attach_timeout)
        except TimeoutError as exc:
            raise StepFailed(f"cannot read the running recorder's bag_dir ({exc}): is "
                             'demo_recorder running on ROS_DOMAIN_ID='
                             f'{self.domain}?') from None
        values = [v.string_value for v in answer.values]
        if len(values) != 2 or not values[0]:
            raise StepFailed(f"the running recorder's parameters give no bag_dir ({values})")
        bag_dir, data_root = Path(values[0]), Path(values[1] or '.')
        return bag_dir if bag_dir.is_absolute() else self.root / data_root / bag_dir

    def stop(self) -> bool:
        ok = self.stop_nodes()
        _log('every process stopped' + (' cleanly' if ok else ''))
        return ok

    def log(self, text: str) -> None:
        _log(text)

    def died(self, name: str, proc: Any) -> str:
        return f'{name} died (exit {proc.popen.poll()}):\n{proc.output()[-3000:]}'

    def place_dough(self, dough: Dough, *, wait_detection: bool = True) -> Dough | None:
        """Put the dough at a pose and wait until the detector reports it there."""
        from tp_gmm_runtime.messages import arrays_to_pose
        q = rotation_to_quaternion(yaw_rotation(dough.yaw))
        since = time.monotonic()
        self.dough_pub.publish(arrays_to_pose([dough.x, dough.y, 0.0], q, 'wam_base'))

        def truth_there() -> bool:
            msgs = [m for m, t in zip(self.truth.messages, self.truth.times) if t >= since]
            return bool(msgs) and np.hypot(msgs[-1].pose.position.x - dough.x,
                                           msgs[-1].pose.position.y - dough.y) < 1e-3
        self.wait('the simulator to place the dough', truth_there, 10)
        if not wait_detection:
            return None
        found: list[Dough] = []

        def detected_there() -> bool:
            msgs = [m for m, t in zip(self.detected.messages,
                                      self.detected.times) if t >= since + 0.3]
            if len(msgs) < 3:
                return False
            d = _dough_from_pose(msgs[-1])
            err = np.hypot(d.x - dough.x, d.y - dough.y)
            angle = abs((d.yaw - dough.yaw + math.pi / 2) % math.pi - math.pi / 2)
            if err < 0.01 and angle < math.radians(3):
                found.append(d)
                return True
            return False
        self.wait('the detector to see the dough (within 1 cm, 3 deg)', detected_there, 20)
        return found[-1]

    def _measured_for(self) -> float:
        """Driver time (s) covered by the samples recorded so far."""
        with self.tool_lock:
            return self.tool[-1][1] - self.tool[0][1] if len(self.tool) > 1 else 0.0

    def measure(self, action: Callable[[], Any]) -> tuple[Any, np.ndarray, np.ndarray]:
        """Run ``action`` while recording the measured tool poses and the commanded attractors.

        Returns its result, the (T, 4) tool samples and the (C, 4) commands, each row
        ``[stamp, x, y, z]`` in the driver's time (simulated time for the simulator). A
        command's time is the driver's at the moment it was published: the publication
        times (DDS source timestamps, one clock on this host) of the tool poses map onto
        their stamps, whatever delays this process has in taking the messages.
        """
        with self.tool_lock:
            self.tool.clear()
            self.commands.clear()
        start = time.time()      # the clock of the DDS source timestamps
        self.recording_tool = True
        try:
            result = action()
        finally:
            self.recording_tool = False
        with self.tool_lock:
            samples, commands = measured_rows(self.tool, self.commands, start=start)
        return result, samples, commands

    # ---------------------------------------------------------------- steps
    def teach(self) -> list[Any]:
        from .demo_report import Run
        runs = []
        for i, dough in enumerate(TRAIN_DOUGHS, start=1):
            self.call('/wam_sim/reset')
            detected = self.place_dough(dough)
            self.call('/demo_recorder/start')
            message, samples, _ = self.measure(lambda: self.call('/wam_sim/teach',
                                                                 timeout=120))
            stop = self.call('/demo_recorder/stop')
            run = Run(f'demonstration {i}', 'demonstration', dough,
                      samples[:, 0] - samples[0, 0], samples[:, 1:], detected=detected)
            runs.append(run)
            _log(f'demonstration {i}/{len(TRAIN_DOUGHS)} for the dough at '
                 f'({dough.x:.2f}, {dough.y:.2f}) m, yaw {math.degrees(dough.yaw):.0f} deg: '
                 f'{message}; recorder: {stop}')
        return runs

    def train(self) -> str:
        message = self.call('/trainer/train', timeout=300)
        _log(f'training: {message}')
        return message

    def reproduce(self, situation: Situation) -> Any:
        from .demo_report import Run
        self.call('/wam_sim/reset')
        detected = self.place_dough(situation.dough)
        if not self.wait_model():
            raise StepFailed('the reproducer has no model')
        since = time.monotonic()
        moved: dict[str, float] = {}
        log_mark = self._reproducer_log_size()

        def run_movement() -> None:
            # Right after start-up the reproducer may not have discovered the driver yet and
            # (rightly) refuses with 'driver is silent': ask again for a few seconds.
            deadline = time.monotonic() + 10
            while True:
                try:
                    self.call('/reproducer/start')
                    break
                except StepFailed as exc:
                    if 'driver is silent' not in str(exc) or time.monotonic() > deadline:
                        raise
                    time.sleep(0.2)
            started = time.monotonic()
            while True:
                self.check_alive()
                status = [m.data for m, t in zip(self.repro_status.messages,
                                                 self.repro_status.times) if t >= since]
                ended = bool(status) and status[-1] in ('done', 'stopped')
                if ended or any(s.startswith('error') for s in status):
                    break
                due = situation.moved_to is not None and 'at' not in moved
                if due and self._measured_for() >= situation.move_at:
                    moved['at'] = self._measured_for()
                    self.place_dough(situation.moved_to, wait_detection=False)
                    _log(f'  moved the dough to ({situation.moved_to.x:.2f}, '
                         f'{situation.moved_to.y:.2f}) m, '
                         f'yaw {math.degrees(situation.moved_to.yaw):.0f} deg at t = '
                         f'{moved["at"]:.1f} s')
                if time.monotonic() - started > 120:
                    raise StepFailed('the reproduction did not finish within 120 s')
                time.sleep(0.02)
            final = [m.data for m in self.repro_status.messages][-1]
            if final != 'done':
                raise StepFailed(f'reproduction ended with status {final!r}')

        _, samples, commands = self.measure(run_movement)
        dough = situation.moved_to or situation.dough
        planned = self.planned.last
        planned_x = None
        if planned is not None:
            planned_x = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                                  for p in planned.poses])
        t0 = samples[0, 0]
        commands[:, 0] -= t0
        run = Run(situation.name, situation.kind, dough, samples[:, 0] - t0, samples[:, 1:],
                  detected=detected, dough_before=situation.dough if situation.moved_to else None,
                  moved_at=moved.get('at'), planned=planned_x, commands=commands)
        run.node_speed = self._reproducer_peak_speed(log_mark)
        return run

    def _reproducer_log_size(self) -> int:
        proc = self.group.nodes.get('reproducer')
        return len(proc.output()) if proc is not None else 0

    def _reproducer_peak_speed(self, since: int) -> float | None:
        """The reproducer's own largest attractor step (m/s, on its clock) for the movement
        logged after ``since``, from its 'movement done' line (None when attached: no log)."""
        proc = self.group.nodes.get('reproducer')
        if proc is None:
            return None
        found = re.findall(r'fastest attractor step ([0-9.]+) m/s', proc.output()[since:])
        return float(found[-1]) if found else None

    def wait_model(self) -> bool:
        def loaded() -> bool:
            last = self.repro_status.last
            return last is not None and ('model loaded' in last.data
                                         or last.data in ('done', 'stopped'))
        try:
            self.wait('the reproducer to load the model', loaded, 30)
        except StepFailed:
            return False
        return True

    def camera_snapshot(self, truth: Dough) -> Path | None:
        """Grab one camera frame, run the detector's vision on it, draw the result."""
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import CameraInfo, Image

        from tp_gmm_nodes.dough_vision import PinholeCamera, detect_dough, image_from_buffer
        from tp_gmm_nodes.ros_client import BEST_EFFORT, LATCHED
        from tp_gmm_runtime.messages import pose_to_arrays

        from .demo_report import camera_view_figure
        images = self.client.collect('/camera/image_raw', Image, BEST_EFFORT)
        infos = self.client.collect('/camera/camera_info', CameraInfo, BEST_EFFORT)
        poses = self.client.collect('/camera/pose', PoseStamped, LATCHED)
        self.wait('a camera image', lambda: min(len(images), len(infos), len(poses)) > 0, 20)
        img_msg, info = images.last, infos.last
        position, quaternion = pose_to_arrays(poses.last)
        camera = PinholeCamera.from_ros(np.array(info.k).reshape(3, 3), info.width, info.height,
                                        position, quaternion)
        image = image_from_buffer(img_msg.data, img_msg.height, img_msg.width, img_msg.encoding,
                                  img_msg.step)
        result = detect_dough(image, camera)
        return camera_view_figure(self.results / f'{self.prefix}_camera_view.png', image, camera,
                                  result.detection, truth)


def _demo_runs_from_bags(folder: Path) -> list[Any]:
    """The recorded demonstrations, read back from their bags in ``folder`` (what the trainer
    used).

    Raises
    ------
    StepFailed
        If the folder holds no readable demonstration.
    """
    from tp_gmm_nodes.bag_io import find_bags
    from tp_gmm_nodes.demonstrations import load_demonstrations

    from .demo_report import Run
    try:
        bags, _ = find_bags(folder)
    except ValueError:
        raise StepFailed(f'reading the demonstrations back: {_show(folder)} does not exist or '
                         'is not a folder') from None
    demos = load_demonstrations(bags).demos
    if not demos:
        raise StepFailed(f'reading the demonstrations back: no usable bag in {_show(folder)}')
    runs = []
    for i, demo in enumerate(demos, start=1):
        p, R = demo.frame_pose('dough')
        dough = Dough(p[0], p[1], math.atan2(R[1, 0], R[0, 0]))
        runs.append(Run(f'demonstration {i}', 'demonstration', dough, np.asarray(demo.t),
                        np.asarray(demo.x)))
    return runs


@dataclass
class Outcome:
    """What a run produced: the steps that failed, the training answer, the measured runs."""

    failed: list[str] = field(default_factory=list)
    training: str = ''
    demos: list[Any] = field(default_factory=list)
    reproductions: list[Any] = field(default_factory=list)
    metrics: list[Any] = field(default_factory=list)


def measured_rows(tool: Any, commands: Any, *, start: float) -> tuple[np.ndarray, np.ndarray]:
    """The tool samples ``[stamp, x, y, z]`` and the commands ``[time, x, y, z]`` published
    at or after ``start`` (wall clock, s), commands timed on the driver's clock.

    ``tool`` rows are ``(published, stamp, x, y, z)``, ``commands`` rows ``(published, x, y,
    z)``. Rows published before ``start`` are dropped: a busy operator takes queued messages
    late, and the tool poses of before a reset would otherwise open the measurement.
    """
    tool = np.array(tool, dtype=float).reshape(-1, 5)
    commands = np.array(commands, dtype=float).reshape(-1, 4)
    tool, commands = tool[tool[:, 0] >= start], commands[commands[:, 0] >= start]
    if len(tool) >= 2:
        commands[:, 0] = np.interp(commands[:, 0], tool[:, 0], tool[:, 1])
    return tool[:, 1:], commands


def run(args: argparse.Namespace) -> int:
    """The subcommand's steps, then the results in ``results/``; returns the exit status."""
    t0 = time.monotonic()
    pipeline = Pipeline(args)
    outcome = Outcome()
    try:
        if args.command == 'train':
            pipeline.start(['trainer'])
            pipeline.connect()
            outcome.training = pipeline.train()
        else:
            _simulate(pipeline, outcome)
    except StepFailed as exc:
        outcome.failed.append(str(exc))
        _log(f'FAILED: {exc}')
    except KeyboardInterrupt:    # Ctrl-C: say so, stop the nodes, keep what was measured
        outcome.failed.append('interrupted (SIGINT)')
        _log('interrupted: stopping the nodes')
    except Exception as exc:  # report, clean up, fail
        outcome.failed.append(f'{type(exc).__name__}: {exc}')
        _log(f'FAILED with an unexpected error:\n{traceback.format_exc()}')
    finally:
        if not pipeline.stop():
            outcome.failed.append('a process did not exit cleanly')
    _write_results(pipeline, outcome, time.monotonic() - t0)
    if outcome.metrics:
        from .demo_report import metrics_table
        print(metrics_table(outcome.metrics), flush=True)
    seconds = time.monotonic() - t0
    if outcome.failed:
        _log(f'{len(outcome.failed)} step(s) FAILED after {seconds:.0f} s:')
        for f in outcome.failed:
            print(f'  - {f}', flush=True)
        return 1
    _log(f'all steps succeeded in {seconds:.0f} s')
    return 0


def _simulate(pipeline: Pipeline, outcome: Outcome) -> None:
    """Steps 1-4 in the simulator: teach and train (``all``), a camera snapshot, reproductions."""
    command = pipeline.args.command
    nodes = ['wam_sim', 'dough_detector', 'reproducer', 'live_view']
    if command == 'all':
        nodes[2:2] = ['demo_recorder', 'trainer']
    pipeline.start(nodes)
    pipeline.connect()
    pipeline.wait('the simulator and the detector',
                  lambda: pipeline.dough_status.last is not None and len(pipeline.truth) > 0, 60)
    from tp_gmm_nodes.live_scene import live_view_line
    _log(live_view_line(pipeline.group.nodes.get('live_view')))
    if command == 'all':
        if pipeline.args.attach:     # the running recorder decides where the bags go
            pipeline.bag_dir = pipeline.recorder_bag_dir()
        _log(f'step 1: {len(TRAIN_DOUGHS)} demonstrations by the simulated teacher, recorded into '
             f'{_show(pipeline.bag_dir)}/')
        outcome.demos = pipeline.teach()
        _log('step 2: training (EM) through /trainer/train')
        outcome.training = pipeline.train()
    else:
        _log(f'reproducing with {pipeline.model_path}')
    _log('step 3: camera snapshot with the detected dough')
    pipeline.call('/wam_sim/reset')
    pipeline.place_dough(SITUATIONS[2].dough)
    _log(f'  -> {_show(pipeline.camera_snapshot(SITUATIONS[2].dough))}')
    _log(f'step 4: {len(SITUATIONS)} reproductions for new dough poses')
    for situation in SITUATIONS:
        _reproduce(pipeline, situation, outcome)
    if command == 'all' and outcome.demos:
        # The figure shows the demonstrations as the bags hold them (what the trainer used);
        # if reading them back fails (a failed step), it keeps the live measurements.
        recorded = pipeline.attempt(_demo_runs_from_bags, pipeline.root / pipeline.bag_dir,
                                    failed=outcome.failed)
        if recorded is not None:
            outcome.demos = recorded


def _reproduce(pipeline: Pipeline, situation: Situation, outcome: Outcome) -> None:
    """One reproduction, measured and evaluated (a failure is recorded, the others go on)."""
    from .demo_report import evaluate
    repro = pipeline.attempt(pipeline.reproduce, situation, failed=outcome.failed,
                             label=situation.name)
    if repro is None:
        return
    outcome.reproductions.append(repro)
    demo = None
    if situation.kind == 'demonstrated':
        demo = next((d for d in outcome.demos if d.dough == situation.dough), None)
    m = evaluate(repro, demo)
    outcome.metrics.append(m)
    extra = (f', RMSE vs its demonstration {m.rmse_vs_demonstration_m:.3f} m'
             if m.rmse_vs_demonstration_m is not None else '')
    track = (f', tracking error {m.tracking_rmse_m:.3f} m RMS'
             if m.tracking_rmse_m is not None else '')
    start = ''
    if m.start_error_m is not None:
        start = (f'; start error {1000 * m.start_error_m:.1f} mm, largest attractor speed '
                 f'{m.max_attractor_speed_m_s:.2f} m/s')
    _log(f'  {situation.name} ({situation.kind}): elongation {m.elongation_m:.3f} m (rolled '
         f'{m.rolled_minor_m:.3f} m along the minor axis, {m.rolled_major_m:.3f} m along the '
         'major), distance to the dough centre while rolling '
         f'{m.rolling_distance_to_centre_mean_m:.3f} m (max '
         f'{m.rolling_distance_to_centre_max_m:.3f}){extra}{track}{start}; detection error '
         f'{1000 * (m.detection_position_error_m or 0):.1f} mm, '
         f'{m.detection_angle_error_deg or 0:.1f} deg')


def _write_results(pipeline: Pipeline, outcome: Outcome, seconds: float) -> None:
    """The measured paths, the top view and the metrics into ``results/``."""
    from .demo_report import save_paths, top_view_figure, write_metrics
    prefix = pipeline.results / pipeline.prefix
    runs = outcome.demos + outcome.reproductions
    if runs:
        save_paths(f'{prefix}_paths.npz', runs)
        fig = top_view_figure(f'{prefix}_top_view.png', outcome.demos, outcome.reproductions,
                              {m.name: m for m in outcome.metrics})
        _log(f'top view -> {_show(fig)}')
    out = write_metrics(f'{prefix}_metrics.json', outcome.metrics, {
        'command': pipeline.args.command, 'training': outcome.training,
        'bag_dir': str(pipeline.bag_dir), 'model': str(pipeline.model_path),
        'failed': outcome.failed, 'seconds': round(seconds, 1)})
    _log(f'metrics -> {_show(out)}')
    if pipeline.args.command != 'train':
        from tp_gmm_nodes.scene_picture import report
        for line in report(Path(f'{prefix}_scene.mcap'), Path(f'{prefix}_scene_view.png'),
                           _show, title=f'make demo ({pipeline.prefix}): the live view\'s scene'):
            _log(line)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line of ``demo_pipeline`` (``--help`` lists it)."""
    parser = argparse.ArgumentParser(prog='demo_pipeline', description=__doc__.split('\n\n')[0])
    parser.add_argument('command', nargs='?', default='all', choices=['all', 'train', 'reproduce'],
                        help='all: teach, train, reproduce (default); train: from existing bags; '
                             'reproduce: with an existing model')
    parser.add_argument('--gui', action='store_true', help='show the PyBullet window')
    parser.add_argument('--data-root', default='.', help='folder that bags, models and results '
                                                         'are under (default .)')
    parser.add_argument('--bag-dir', default=None, help='bags to write (all) or read (train); '
                                                        'default bags/run_<time>')
    parser.add_argument('--model', default=None,
                        help='model file (default results/demo_model.npz)')
    parser.add_argument('--results', default='results', help='output folder (default results)')
    parser.add_argument('--domain', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one in 101-200)')
    parser.add_argument('--attach', action='store_true',
                        help='start no process: drive nodes already running (ros2 launch, docker '
                             'compose) on $ROS_DOMAIN_ID; the bags are read where the running '
                             "recorder writes them (its bag_dir)")
    parser.add_argument('--attach-timeout', type=float, default=30.0, metavar='S',
                        help='with --attach: seconds to wait for the running nodes\' services '
                             '(default 30)')
    parser.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                        help='override a node parameter, e.g. --param '
                             'reproducer.stiffness_min=300.0 (repeatable)')
    args = parser.parse_args(argv)
    if args.command == 'train' and not args.bag_dir:
        parser.error('train needs --bag-dir')
    return args


def main(argv: list[str] | None = None) -> int:
    return run(parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
