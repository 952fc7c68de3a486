"""``live_view``: the suite's scene, live in Foxglove (or Lichtblick) over a WebSocket.

Subscribes to the suite's topics (the served model, the Eq. 5 products, the planned path,
the reproducer's status, every task frame's pose topic, the measured tool pose, the
impedance command, the joint states, the object's size) and serves, with the Foxglove SDK,
the scene of :mod:`tp_gmm_nodes.scene`: task frames as axes, the products' Gaussians as
ellipsoids coloured by their activation at the movement time, the planned path ahead, the
commanded attractor with its stiffness ellipsoid, the measured tool path behind, the served
model's demonstrations, the task object and the arm's links (from the URDF and the joint
states; the tool only without them). ``mcap_path`` writes the same scene into an mcap file.

It is off the control path by construction: a process of its own (at ``niceness``), its
subscriptions best effort or latched and one message deep, its callbacks only hand the
message over (:class:`~tp_gmm_nodes.live_scene.Inbox`: a newer message replaces an untaken
one, counted as dropped); the scene is built in a thread at ``rate`` and only while a client
is subscribed or a file records; the SDK queues at most ``message_backlog`` messages per
client and drops the oldest. The logic lives in :mod:`tp_gmm_nodes.live_scene`.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from functools import partial
from pathlib import Path

import rclpy.logging
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from nav_msgs.msg import Path as PathMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from tp_gmm_runtime import qos
from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node

from . import scene
from .live_scene import Inbox, LiveViewConfig, SceneSinks, SceneState, serving_line
from .paths import display_path, resolve_under_root
from .urdf_model import RobotModel, find_wam_urdf

__all__ = ['LiveView', 'main']

_STATS_PERIOD = 1.0      # s between two stats messages (counts of received and dropped inputs)


def _lower_priority(niceness: int) -> str:
    """Niceness for this process and, where the kernel groups processes by session
    (autogroup: niceness then only counts within the group), for its group too."""
    if niceness <= 0:
        return 'ordinary scheduling'
    os.setpriority(os.PRIO_PROCESS, 0, niceness)
    group = Path('/proc/self/autogroup')
    try:
        group.write_text(str(niceness))
        return f'niceness {niceness} (process and session group)'
    except OSError:
        return f'niceness {niceness} (process)'


def _restore_priority() -> None:
    """Ordinary scheduling again for the stop: a niced view on a saturated machine gets so
    little CPU that its cleanup would outlast the operator's patience (it was killed after
    13 s at load 24). Lowering the niceness needs root or CAP_SYS_NICE; without, it stays."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0)
        Path('/proc/self/autogroup').write_text('0')
    except OSError:
        pass


class LiveView(ConfiguredNode, name='live_view', config=LiveViewConfig):
    """Wires the subscriptions to the inbox and runs the scene thread; see the module doc."""

    def wire(self, c: LiveViewConfig) -> None:
        scheduling = _lower_priority(c.niceness)
        robot, arm = self._robot(c)
        self.inbox = Inbox(samples=max(2, int(c.trail_seconds * c.trail_rate)),
                           sample_period=1.0 / c.trail_rate)
        self.state = SceneState(c, robot)
        root = Path(c.data_root).resolve()
        mcap = self._mcap_path(c, root)
        try:
            self.sinks = SceneSinks(c.host, c.port, backlog=c.message_backlog, mcap_path=mcap,
                                    on_subscribe=self.inbox.mark)
        except Exception as exc:         # the SDK's errors: an address it cannot bind
            raise LiveViewConfig.error_type('host', f'{c.host!r} with port {c.port}: cannot serve '
                                            f'({type(exc).__name__}: {exc})') from exc
        if self.sinks.fallback:
            self.get_logger().warning(self.sinks.fallback)
        self._subscribe(c)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._loop, name='scene', daemon=True)
        self._thread.start()
        recording = f'; recording into {display_path(mcap, root)}' if mcap else ''
        self.get_logger().info(f'{arm}; {scheduling}{recording}')
        self.get_logger().info(serving_line(c.host, self.sinks.port))

    @staticmethod
    def _mcap_path(c: LiveViewConfig, root: Path) -> Path | None:
        if not c.mcap_path:
            return None
        try:
            return resolve_under_root(c.mcap_path, root, what='mcap_path')
        except ValueError as exc:
            raise LiveViewConfig.error_type('mcap_path', str(exc)) from exc

    def _robot(self, c: LiveViewConfig) -> tuple[RobotModel | None, str]:
        """The arm's model and a sentence saying what is drawn."""
        if not c.joint_states_topic:
            return None, 'arm: the tool only (no joint_states_topic)'
        path = Path(c.urdf_path) if c.urdf_path else find_wam_urdf()
        if path is None:
            return None, 'arm: the tool only (no urdf_path and wam_sim_bridge is not installed)'
        try:
            robot = RobotModel.from_urdf(path.read_text())
        except (OSError, ValueError) as exc:
            self.get_logger().error(f'urdf_path {path}: {exc}; drawing the tool only')
            return None, 'arm: the tool only (the URDF could not be read)'
        return robot, (f'arm: {len(robot.links)} links of {path.name} placed by '
                       f'{c.joint_states_topic}')

    def _subscribe(self, c: LiveViewConfig) -> None:
        inbox = self.inbox
        for topic, kind, key, profile in (
                (c.model_topic, UInt8MultiArray, 'model', qos.LATCHED),
                (c.products_topic, Float64MultiArray, 'products', qos.LATCHED),
                (c.path_topic, PathMsg, 'path', qos.LATCHED),
                (c.command_topic, Float64MultiArray, 'command', qos.OBSERVER),
                (c.joint_states_topic, JointState, 'joints', qos.OBSERVER),
                (c.object_size_topic, Vector3Stamped, 'object_size', qos.OBSERVER)):
            if topic:
                self.create_subscription(kind, topic, partial(inbox.put, key), profile)
        for spec in self.state.frames.pose_frames:
            self.create_subscription(PoseStamped, spec.topic,
                                     partial(inbox.put, f'frame:{spec.name}'), qos.OBSERVER)
        if c.status_topic:
            self.create_subscription(String, c.status_topic,
                                     lambda m: inbox.put_status(m.data), qos.LATCHED)
        self.create_subscription(PoseStamped, c.tool_pose_topic, self._on_tool, qos.OBSERVER)

    def _on_tool(self, msg: PoseStamped) -> None:
        self.inbox.put('tool', msg)
        p, s = msg.pose.position, msg.header.stamp
        self.inbox.put_sample(s.sec + 1e-9 * s.nanosec, (p.x, p.y, p.z))

    # ------------------------------------------------------------ scene thread
    def _loop(self) -> None:
        period = 1.0 / self.config.rate
        next_stats = 0.0
        while not self._closing.wait(period):
            try:
                next_stats = self._tick(next_stats)
            except Exception as exc:     # a failed update is logged; the next one may work
                self.get_logger().error(f'scene update failed: {type(exc).__name__}: {exc}')

    def _tick(self, next_stats: float) -> float:
        slots, status, samples = self.inbox.take()
        now = self.get_clock().now().nanoseconds * 1e-9
        marks = self.inbox.take_marks()
        if marks:
            self.state.mark(marks)
            self.get_logger().info(f'a client subscribed to {len(marks)} channels '
                                   f'({len(self.sinks.listener.clients)} clients so far)')
        if not self.sinks.active:        # nobody looks: the inputs are decoded, nothing built
            self.state.take(slots, status, now)
            return next_stats
        out, events = self.state.update(slots, status, samples, now)
        stamp = int(now * 1e9)
        for key, msg in out:
            self.sinks.log(key, msg, stamp)
        for level, text in events:
            self._log(level, text)
            self.sinks.log('log', scene.log_message(level, text, stamp=now), stamp)
        if time.monotonic() >= next_stats:
            self.sinks.log('stats', {**self.inbox.counts(),
                                     'clients': len(self.sinks.listener.clients)}, stamp)
            return time.monotonic() + _STATS_PERIOD
        return next_stats

    def _log(self, level: str, text: str) -> None:
        # rclpy ties a severity to each call site: one call per severity.
        if level == 'warning':
            self.get_logger().warning(text)
        elif level == 'error':
            self.get_logger().error(text)
        else:
            self.get_logger().info(text)

    def close(self) -> None:
        """Stop the scene thread, the server and finish the mcap file (bounded in time)."""
        _restore_priority()
        self._closing.set()
        self._thread.join(timeout=5.0)
        counts = self.inbox.counts()
        written = self.sinks.close()
        dropped = ', '.join(f'{k} {v}' for k, v in sorted(counts['dropped'].items())) or 'none'
        # Not the node's logger: a stop signal may have shut its context (and /rosout) down.
        rclpy.logging.get_logger('live_view.stopped').info(
            f'stopped: inputs dropped before being drawn: {dropped}'
            + (f'; scene written to {written}' if written else ''))


def main(args: list[str] | None = None) -> int:
    return run_node(LiveView, args=args, summary=__doc__)


if __name__ == '__main__':
    sys.exit(main())
