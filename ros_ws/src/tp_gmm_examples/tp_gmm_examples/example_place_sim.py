"""The worked example on the simulated WAM: the ``wam_sim`` process in its place scene.

:mod:`tp_gmm_examples.example_place` runs the place task either against a stand-in driver or,
by default, against the simulated arm (``wam_sim_bridge.wam_sim`` with ``scene: place``, its
own process like every node; nothing of ``wam_sim_bridge`` is imported here). This module
is the operator's side of the simulator:

* :func:`wam_sim_command`: the simulator's command line for the task's parameters file, its
  driver topics remapped to the file's (``/wam/tool_pose`` -> ``tool_pose_topic``, ...), the
  fixture's and the target's poses on the file's frame topics, ``frame_id`` its base frame;
* :class:`SimulatedCell`: the teach step (reset, fixture and target placed, ``/wam_sim/teach``
  between the recorder's start and stop), the frames moved through the simulator's fixture
  and target commands (:class:`SimFrames`), and what is measured during a movement
  (:class:`SimDriver`: the commands, the **measured** tool poses, the object's true pose).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from tp_gmm_core.tasks.approach_place import PlaceDemonstration, PlaceSituation, TablePose
from tp_gmm_nodes.launching import node_command

from .example_place_report import PlaceTaskConfig
from .node_operator import StepFailed

__all__ = ['DEMO_DURATION', 'SimDriver', 'SimFrames', 'SimulatedCell', 'real_time_factor',
           'wam_sim_command']

DEMO_DURATION = 10.0
"""Length of a demonstration of the simulated teacher (s): the task's nominal duration."""
_FRAME_COMMANDS = {'object': '/wam_sim/fixture_command', 'target': '/wam_sim/target_command'}
_OBJECT_TRUTH = '/object/ground_truth'
_GRIPPER = '/wam_sim/gripper'


def _parent(topic: str) -> str:
    return topic.rsplit('/', 1)[0] or ''


def wam_sim_command(config: PlaceTaskConfig, *, seed: int, gui: bool = False) -> list[str]:
    """``python -m wam_sim_bridge.wam_sim`` for the task: scene ``place``, real time, camera
    off, the teacher's demonstrations :data:`DEMO_DURATION` long (seeded), its topics remapped
    to the parameters file's."""
    driver = _parent(config.tool_topic)
    mode_topic = str(config.params['reproducer'].get('mode_topic', f'{driver}/mode'))
    remaps = {'/wam/tool_pose': config.tool_topic,
              '/wam/impedance_command': config.command_topic,
              '/wam/mode': mode_topic, '/wam/mode_state': f'{mode_topic}_state',
              '/wam/joint_states': f'{driver}/joint_states',
              '/wam/command_status': f'{driver}/command_status',
              '/fixture/pose': config.object_frame.topic,
              '/target/pose': config.target_frame.topic}
    params = {'scene': 'place', 'real_time': True, 'camera_enabled': False, 'gui': gui,
              'frame_id': config.base_frame, 'teach_duration': DEMO_DURATION,
              'teach_seed': int(seed), 'teach_variability': 1.0}
    return node_command('wam_sim_bridge.wam_sim', params=params,
                        remaps={k: v for k, v in remaps.items() if k != v})


def _pose_msg(pose: TablePose, frame_id: str) -> Any:
    from tp_gmm_runtime.messages import arrays_to_pose
    return arrays_to_pose([pose.x, pose.y, 0.0], pose.quaternion, frame_id)


class SimDriver:
    """What the operator measures of the simulated arm during a movement: every impedance
    command (``commands``: rows ``[sent, x, y, z, qx, qy, qz, qw]``, ``sent`` the DDS source
    timestamp, system clock) and every measured tool pose (``tool``: rows
    ``[sent, stamp, x, y, z, qx, qy, qz, qw]``, ``stamp`` simulated time), kept while
    recording (:meth:`follow_from` .. :meth:`idle`) and published since :meth:`follow_from`
    (a starved operator still receives a backlog of before it: counted, it made the bag of a
    demonstration look 345 tool poses short beside two busy processes); the same interface as
    the stand-in driver's."""

    def __init__(self, client: Any, config: PlaceTaskConfig) -> None:
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import Float64MultiArray

        from tp_gmm_nodes.ros_client import RELIABLE
        from tp_gmm_runtime.qos import COLLECT
        self.lock = threading.Lock()
        self.commands: list[list[float]] = []
        self.tool: list[list[float]] = []
        self.recording = False
        self.since_ns = 0       # what was published before follow_from is not recorded
        client.node.create_subscription(Float64MultiArray, config.command_topic,
                                        self._on_command, RELIABLE)
        client.node.create_subscription(PoseStamped, config.tool_topic, self._on_tool, COLLECT)

    def _on_command(self, msg: Any, info: Any) -> None:
        from tp_gmm_runtime.messages import decode_impedance
        if not self.recording or info['source_timestamp'] < self.since_ns:
            return
        try:
            cmd = decode_impedance(msg)
        except ValueError:
            return
        q = cmd.quaternion / np.linalg.norm(cmd.quaternion)
        with self.lock:
            self.commands.append([info['source_timestamp'] * 1e-9, *cmd.position, *q])

    def _on_tool(self, msg: Any, info: Any) -> None:
        if not self.recording or info['source_timestamp'] < self.since_ns:
            return
        from tp_gmm_runtime.messages import pose_to_arrays, stamp_to_seconds
        p, q = pose_to_arrays(msg)
        with self.lock:
            self.tool.append([info['source_timestamp'] * 1e-9, stamp_to_seconds(msg.header.stamp),
                              *p, *q])

    def follow_from(self, x: Any = None, q: Any = None) -> None:
        """Forget what was recorded and record from now on (the arm is where it is: ``x``,
        ``q`` are not used)."""
        with self.lock:
            self.commands, self.tool = [], []
            self.since_ns = time.time_ns()      # the publishers' clock (DDS source timestamps)
            self.recording = True

    def idle(self) -> list[list[float]]:
        """Stop recording; returns the commands recorded since :meth:`follow_from`."""
        with self.lock:
            self.recording = False
            return list(self.commands)

    def measured(self) -> np.ndarray:
        """The tool poses recorded, (T, 9) (see the class doc)."""
        with self.lock:
            return np.array(self.tool, dtype=float).reshape(-1, 9)

    def simulated_times(self, sent: np.ndarray) -> np.ndarray:
        """The simulated time (s) at system-clock times ``sent`` (C,): interpolated between
        the tool poses recorded (each published at a known system time with its simulated
        stamp); the reproducer runs on the simulator's clock (``use_sim_time``)."""
        tool = self.measured()
        if len(tool) < 2:
            raise ValueError('fewer than two tool poses recorded: no simulated clock')
        return np.interp(sent, tool[:, 0], tool[:, 1])

    def movement_time(self) -> float | None:
        """The simulated time since the first command (None before it): the reproducer's
        movement time, on the simulator's clock."""
        with self.lock:
            if not self.commands or len(self.tool) < 2:
                return None
            sent = self.commands[0][0]
            first = next((i for i, row in enumerate(self.tool) if row[0] >= sent),
                         len(self.tool) - 1)
            start = self.tool[max(first - 1, 0)][1]
            return float(self.tool[-1][1] - start)

    def stop(self) -> None:
        self.recording = False


class SimFrames:
    """Moves the fixture (the task's object frame) and the target in the simulator, which
    publishes their poses as trackers would; the interface of the stand-in trackers."""

    def __init__(self, client: Any, config: PlaceTaskConfig) -> None:
        from geometry_msgs.msg import PoseStamped
        self.base_frame = config.base_frame
        self.pubs = {frame: client.publisher(topic, PoseStamped)
                     for frame, topic in _FRAME_COMMANDS.items()}

    def set(self, frame: str, pose: TablePose | None) -> None:
        """Move ``frame`` ('object': the fixture, with the object in it unless it is held;
        'target') to ``pose``; None changes nothing (the simulator always publishes)."""
        if pose is not None:
            self.pubs[frame].publish(_pose_msg(pose, self.base_frame))

    def stop(self) -> None:
        pass


class SimulatedCell:
    """The simulator's side of the steps (module doc); ``call`` and ``wait`` are the
    operator's (:class:`~tp_gmm_examples.node_operator.NodeOperator`)."""

    def __init__(self, client: Any, config: PlaceTaskConfig, call: Callable[..., str],
                 wait: Callable[[str, Callable[[], bool], float], None]) -> None:
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import String

        from tp_gmm_nodes.ros_client import LATCHED, RELIABLE
        self.config, self.call, self.wait = config, call, wait
        self.driver = SimDriver(client, config)
        self.trackers = SimFrames(client, config)
        self.frames = {'object': client.collect(config.object_frame.topic, PoseStamped,
                                                RELIABLE),
                       'target': client.collect(config.target_frame.topic, PoseStamped,
                                                RELIABLE)}
        self.truth = client.collect(_OBJECT_TRUTH, PoseStamped, RELIABLE)
        self.gripper = client.collect(_GRIPPER, String, LATCHED)

    def place(self, situation: PlaceSituation) -> None:
        """The arm home (``/wam_sim/reset``), fixture (with the object) and target where
        ``situation`` says, and their frames published there."""
        self.call('/wam_sim/reset')
        for frame, pose in (('object', situation.obj), ('target', situation.target)):
            for pub in self.trackers.pubs.values():
                self.wait('the simulator to subscribe to its frame commands',
                          lambda pub=pub: pub.get_subscription_count() > 0, 60)
            self.trackers.set(frame, pose)
            self.wait(f'the simulator to publish the {frame} frame at its new pose',
                      lambda frame=frame, pose=pose: self._published(frame, pose), 60)

    def _published(self, frame: str, pose: TablePose) -> bool:
        from tp_gmm_runtime.messages import pose_to_arrays
        last = self.frames[frame].last
        if last is None:
            return False
        p, q = pose_to_arrays(last)
        yaw = 2 * math.atan2(q[2], q[3])
        return bool(np.hypot(p[0] - pose.x, p[1] - pose.y) < 1e-6
                    and abs(math.remainder(yaw - pose.yaw, 2 * math.pi)) < 1e-6)

    def teach(self, situation: PlaceSituation) -> tuple[str, str, PlaceDemonstration]:
        """One demonstration by the simulated teacher for ``situation``, recorded into a bag:
        the recorder's start answer, its stop answer and the measured demonstration."""
        self.place(situation)
        started = self.call('/demo_recorder/start')
        self.driver.follow_from()
        try:
            # Answered after the demonstration's simulated seconds: on a loaded host the
            # simulation runs slower than real time (0.1x seen beside other test suites).
            self.call('/wam_sim/teach', timeout=DEMO_DURATION * 30 + 60)
        finally:
            self.driver.idle()
        stopped = self.call('/demo_recorder/stop')
        tool = self.driver.measured()
        if len(tool) < 2:
            raise StepFailed('no tool pose arrived during the demonstration on '
                             f'{self.config.tool_topic}')
        demo = PlaceDemonstration(tool[:, 1] - tool[0, 1], tool[:, 2:5], tool[:, 5:9],
                                  situation)
        return started, stopped, demo

    def object_pose(self, settle: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """The object's true pose, ``settle`` simulated seconds from now (it may be falling)."""
        from tp_gmm_runtime.messages import pose_to_arrays, stamp_to_seconds
        self.wait(f'the object\'s pose on {_OBJECT_TRUTH}', lambda: self.truth.last is not None,
                  60)
        since = stamp_to_seconds(self.truth.last.header.stamp)
        self.wait('the object to settle', lambda: stamp_to_seconds(
            self.truth.last.header.stamp) >= since + settle, 60)
        return pose_to_arrays(self.truth.last)

    def gripper_state(self) -> str:
        """``'holding'``, ``'open'`` or ``'unknown'``."""
        last = self.gripper.last
        return 'unknown' if last is None else str(last.data)

    def stop(self) -> None:
        self.driver.stop()


def real_time_factor(tool: np.ndarray) -> float:
    """Simulated seconds per wall-clock second over recorded tool poses (T, 9): their stamps'
    span over their publication times' span (NaN for fewer than two)."""
    if len(tool) < 2:
        return math.nan
    wall = float(tool[-1, 0] - tool[0, 0])
    return float(tool[-1, 1] - tool[0, 1]) / wall if wall > 0 else math.nan

