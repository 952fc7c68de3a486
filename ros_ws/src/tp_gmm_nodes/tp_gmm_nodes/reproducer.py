"""``reproducer``: real-time reproduction of a task-parameterized skill.

Loads a model (``model_path`` and/or the trainer's ``/tp_gmm/model`` topic), follows the
dough frame, republishes the Eq. 5 products whenever the frame moves, and on
``/reproducer/start`` runs the movement: at ``control_rate`` it advances time, runs GMR and
commands the robot's impedance controller (attractor = retrieved mean, stiffness = scaled,
clipped precision). The logic lives in :mod:`tp_gmm_nodes.reproduction` and
:mod:`tp_gmm_nodes.messages`; this file wires it to ROS.
"""
from __future__ import annotations

import math
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from tp_gmm_core import load_model

from .messages import (encode_impedance, encode_products, mixture_markers, path_message,
                       pose_to_arrays, stamp_to_seconds)
from .node_params import Param, declare_parameters, handle_help
from .reproduction import (ImpedancePolicy, Movement, TaskFrames, check_model, model_duration, safe_attractor,
                           tool_orientation)

__all__ = ['PARAMETERS', 'Reproducer', 'check_parameters', 'main']

PARAMETERS = [
    Param('model_path', '', 'model file to load at start-up (empty: wait for the model topic)'),
    Param('model_topic', '/tp_gmm/model', 'topic carrying model files (std_msgs/UInt8MultiArray, transient local)'),
    Param('dough_pose_topic', '/dough/pose', 'dough frame (geometry_msgs/PoseStamped in base_frame)'),
    Param('dough_status_topic', '/dough/status', "detector status ('tracking' / 'lost: ...')"),
    Param('tool_pose_topic', '/wam/tool_pose', 'tool pose from the robot driver (liveness of the driver)'),
    Param('command_topic', '/wam/impedance_command', 'impedance command to the driver (19-value layout)'),
    Param('mode_topic', '/wam/mode', "driver mode switch ('impedance' / 'hold')"),
    Param('base_frame', 'wam_base', 'frame of every published pose, path and marker'),
    Param('control_rate', 200.0, 'rate of GMR steps and impedance commands while moving (Hz)'),
    Param('duration', 0.0, 'movement duration (s); 0 = from the model (longest demonstration)'),
    Param('stiffness_scale', 0.01, 'stiffness per unit of retrieved precision (N/m per 1/m^2)'),
    Param('stiffness_min', 300.0, 'lower bound of the stiffness eigenvalues (N/m): keeps the pin tracking '
          'along directions the demonstrations varied in (friction on the dough)'),
    Param('stiffness_max', 2000.0, 'upper bound of the stiffness eigenvalues (N/m)'),
    Param('max_attractor_speed', 0.5, 'the commanded attractor moves at most this fast (m/s)'),
    Param('pin_radius', 0.03, 'rolling-pin radius (m): the tool point rolls this high above the dough surface'),
    Param('max_penetration', 0.005, 'the attractor never goes more than this (m) below the rolling height'),
    Param('driver_timeout', 0.3, 'no tool pose for this long (s): stop commanding, pause the movement'),
    Param('dough_timeout', 1.0, 'no dough pose for this long (s) while moving: warn, keep the last frames'),
    Param('position_threshold', 0.001, 'dough moves below this (m) keep the current products'),
    Param('angle_threshold_deg', 0.5, 'dough rotations below this (deg) keep the current products'),
    Param('path_steps', 100, 'points of the published planned path'),
    Param('visualisation_rate', 10.0, 'highest rate of marker and path updates (Hz); products are never delayed'),
    Param('use_clock', 'ros', "time base of the movement: 'ros' (node clock, follows use_sim_time) or 'wall'"),
]

_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
_LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
_COMMANDS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def check_parameters(p: dict[str, Any]) -> None:
    """Refuse parameter values the node cannot run with, saying which and why."""
    positive = ('control_rate', 'visualisation_rate', 'driver_timeout', 'dough_timeout', 'stiffness_scale',
                'stiffness_min', 'stiffness_max', 'max_attractor_speed', 'pin_radius')
    for name in positive:
        if not (isinstance(p[name], (int, float)) and math.isfinite(p[name]) and p[name] > 0):
            raise ValueError(f'{name} must be a positive number, got {p[name]!r}')
    for name in ('duration', 'max_penetration', 'position_threshold', 'angle_threshold_deg'):
        if not (isinstance(p[name], (int, float)) and math.isfinite(p[name]) and p[name] >= 0):
            raise ValueError(f'{name} must be a number >= 0, got {p[name]!r}')
    if p['stiffness_min'] > p['stiffness_max']:
        raise ValueError(f"stiffness_min ({p['stiffness_min']}) must not exceed stiffness_max ({p['stiffness_max']})")
    if p['use_clock'] not in ('ros', 'wall'):
        raise ValueError(f"use_clock must be 'ros' or 'wall', got {p['use_clock']!r}")
    if p['path_steps'] < 2:
        raise ValueError(f"path_steps must be at least 2, got {p['path_steps']}")


class Reproducer(Node):
    """Wires the reproduction logic to topics, services and a control timer."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('reproducer', **kwargs)
        self.p = declare_parameters(self, PARAMETERS)
        check_parameters(self.p)
        self.frames = TaskFrames(position_threshold=self.p['position_threshold'],
                                 angle_threshold=math.radians(self.p['angle_threshold_deg']))
        self.policy = ImpedancePolicy(self.p['stiffness_scale'], self.p['stiffness_min'], self.p['stiffness_max'])
        self.model: Any = None
        self.pending_model: Any = None
        self.products: Any = None              # GaussianMixture for the current frames (TP-GMM)
        self.frames_stamp = 0.0
        self.movement: Movement | None = None
        self.last_attractor: np.ndarray | None = None
        self.last_tool_pose = -math.inf
        self.last_dough_pose = -math.inf
        self.driver_silent = False
        self.dough_warned = False
        self.clamp_warned = False
        self.status_text = ''
        self._rejected_logged: dict[str, float] = {}

        self.pub_products = self.create_publisher(Float64MultiArray, '/tp_gmm/products', _LATCHED)
        self.pub_markers = self.create_publisher(MarkerArray, '/tp_gmm/markers', _LATCHED)
        self.pub_path = self.create_publisher(PathMsg, '/tp_gmm/path', _LATCHED)
        self.pub_command = self.create_publisher(Float64MultiArray, self.p['command_topic'], _COMMANDS)
        self.pub_mode = self.create_publisher(String, self.p['mode_topic'], _COMMANDS)
        self.pub_status = self.create_publisher(String, '~/status', _LATCHED)
        self.create_subscription(UInt8MultiArray, self.p['model_topic'], self._on_model, _LATCHED)
        self.create_subscription(PoseStamped, self.p['dough_pose_topic'], self._on_dough, _LATEST)
        self.create_subscription(String, self.p['dough_status_topic'], self._on_dough_status,
                                 QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.create_subscription(PoseStamped, self.p['tool_pose_topic'], self._on_tool_pose, _LATEST)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.period = 1.0 / float(self.p['control_rate'])
        self.create_timer(self.period, self._on_tick)
        self.visualisation_due = False
        self.create_timer(1.0 / float(self.p['visualisation_rate']), self._on_visualisation)
        if self.p['model_path']:
            self._load_file(Path(self.p['model_path']))
        self._status('idle: ' + ('model loaded' if self.model else 'waiting for a model'))

    # ---------------------------------------------------------------- helpers
    def _now(self) -> float:
        if self.p['use_clock'] == 'wall':
            return time.monotonic()
        return self.get_clock().now().nanoseconds * 1e-9

    def _status(self, text: str) -> None:
        if text != self.status_text:
            self.status_text = text
            self.pub_status.publish(String(data=text))

    def _load_file(self, path: Path) -> None:
        try:
            model = load_model(path)
            check_model(model)
        except ValueError as exc:
            self.get_logger().error(f'rejected model_path: {exc}; waiting for {self.p["model_topic"]}')
            return
        self._accept_model(model, f'file {path}')

    # ----------------------------------------------------------------- model
    def _accept_model(self, model: Any, origin: str) -> None:
        if self.movement is not None:
            self.pending_model = (model, origin)
            self.get_logger().info(f'new model from {origin}: applied when the current movement ends')
            return
        self.model = model
        k, _, _ = model._dims()
        self.get_logger().info(f'model from {origin}: {model.model_type}, K={k}, '
                               f'duration {self._duration():.2f} s')
        self._publish_products()
        self._status('idle: model loaded')

    def _on_model(self, msg: UInt8MultiArray) -> None:
        try:
            model = load_model(bytes(msg.data))
            check_model(model)
        except ValueError as exc:
            self.get_logger().error(f'rejected the model from {self.p["model_topic"]}: {exc}')
            return
        self._accept_model(model, self.p['model_topic'])

    def _duration(self) -> float:
        return float(self.p['duration']) if self.p['duration'] > 0 else model_duration(self.model)

    # ---------------------------------------------------------------- frames
    def _on_dough(self, msg: PoseStamped) -> None:
        position, quaternion = pose_to_arrays(msg)
        if msg.header.frame_id and msg.header.frame_id != self.p['base_frame']:
            self.get_logger().warning(f'dough pose in frame {msg.header.frame_id!r}, expected '
                                      f'{self.p["base_frame"]!r}: ignored', throttle_duration_sec=2.0)
            return
        try:
            moved = self.frames.update(position, quaternion)
        except ValueError as exc:
            self._log_rejected_pose(str(exc))
            return
        self.last_dough_pose = self._now()
        if self.dough_warned:
            self.get_logger().info('dough frames are updated again')
            self.dough_warned = False
        if moved:
            self.frames_stamp = stamp_to_seconds(msg.header.stamp)
            self._publish_products()

    def _log_rejected_pose(self, reason: str) -> None:
        """Log a rejected dough pose at most once a second per kind of problem.

        rclpy's throttle is per call site: a burst of different bad poses (NaN, then a non-unit
        quaternion) would log only the first reason. The kind is the reason without its numbers.
        """
        kind = re.sub(r'\[[^\]]*\]|[-+]?\d[\d.e+-]*|\b(nan|inf)\b', '#', reason)
        now = time.monotonic()
        if now - self._rejected_logged.get(kind, -math.inf) >= 1.0:
            self._rejected_logged[kind] = now
            self.get_logger().warning(f'rejected dough pose: {reason}; keeping the last valid frames')

    def _on_dough_status(self, msg: String) -> None:
        if msg.data.startswith('lost'):
            held = 'holding the last valid frames' if self.frames.ready else 'no frames yet'
            self.get_logger().warning(f'detector reports {msg.data!r}: {held}')

    def _publish_products(self) -> None:
        """Eq. 5 products for the current frames, published at once.

        The markers and the planned path follow on the visualisation timer: they cost a
        millisecond or more and must not delay the products or the control loop.
        """
        if self.model is None or not self.frames.ready:
            return
        if hasattr(self.model, 'product'):
            self.products = self.model.product(self.frames.A, self.frames.b, validate=False)
            mix = self.products
            self.pub_products.publish(encode_products(mix.weights, mix.means, mix.covariances,
                                                      frames_stamp=self.frames_stamp,
                                                      frames_seq=self.frames.updates))
        else:
            self.products = None
        self.visualisation_due = True

    def _on_visualisation(self) -> None:
        if not self.visualisation_due or self.model is None or not self.frames.ready:
            return
        self.visualisation_due = False
        stamp = self.get_clock().now().to_msg()
        if self.products is not None:
            mix = self.products
            self.pub_markers.publish(mixture_markers(mix.weights, mix.means, mix.covariances,
                                                     frame_id=self.p['base_frame'], stamp=stamp))
        t = np.linspace(0.0, self._duration(), int(self.p['path_steps']))
        means, _ = self._retrieve(t)
        self.pub_path.publish(path_message(means, tool_orientation(self.frames.rotation),
                                           frame_id=self.p['base_frame'], stamp=stamp))

    def _retrieve(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """GMR at times ``t`` for the current frames (cached products for TP-GMM)."""
        if self.products is not None:
            return self.products.condition([0], t)
        return self.model.reproduce(t, self.frames.A, self.frames.b)

    # ---------------------------------------------------------------- driver
    def _on_tool_pose(self, msg: PoseStamped) -> None:
        self.last_tool_pose = self._now()

    def _driver_alive(self, now: float) -> bool:
        return now - self.last_tool_pose < self.p['driver_timeout']

    # -------------------------------------------------------------- services
    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        now = self._now()
        problem = None
        if self.model is None:
            problem = 'no model loaded (set model_path or call /trainer/train)'
        elif not self.frames.ready:
            problem = f'no valid dough frame received on {self.p["dough_pose_topic"]}'
        elif not self._driver_alive(now):
            problem = f'the robot driver is silent (no {self.p["tool_pose_topic"]} for {self.p["driver_timeout"]} s)'
        if problem:
            response.success, response.message = False, f'cannot start: {problem}'
            self.get_logger().warning(response.message)
            return response
        self.movement = Movement(self._duration(), max_step=10 * self.period)
        self.movement.advance(now, driver_alive=True)
        self.last_attractor = None
        self.last_command_time = now
        self.clamp_warned = False
        self.last_dough_pose = now
        self.pub_mode.publish(String(data='impedance'))
        p = self.frames.position
        response.success = True
        response.message = (f'started: {self.movement.duration:.2f} s movement, {self.model.model_type} '
                            f'K={self.model._dims()[0]}, dough at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})')
        self.get_logger().info(response.message)
        self._status('moving')
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was_moving = self.movement is not None
        self._finish('stopped' if was_moving else 'idle')
        response.success = True
        response.message = 'stopped; robot told to hold' if was_moving else 'nothing was moving; robot told to hold'
        return response

    def _finish(self, status: str) -> None:
        self.movement = None
        self.pub_mode.publish(String(data='hold'))
        self._status(status)
        if self.pending_model is not None:
            model, origin = self.pending_model
            self.pending_model = None
            self._accept_model(model, origin)

    # ----------------------------------------------------------- control tick
    def _on_tick(self) -> None:
        if self.movement is None:
            return
        now = self._now()
        alive = self._driver_alive(now)
        if not alive:
            if not self.driver_silent:
                self.driver_silent = True
                self.get_logger().error(f'robot driver silent (no {self.p["tool_pose_topic"]} for '
                                        f'{self.p["driver_timeout"]} s): commands stopped, movement paused')
                self._status('paused: robot driver silent')
            self.movement.advance(now, driver_alive=False)
            return
        if self.driver_silent:
            self.driver_silent = False
            self.get_logger().info('robot driver is back: resuming the movement')
            self._status('moving')
        if now - self.last_dough_pose > self.p['dough_timeout'] and not self.dough_warned:
            self.dough_warned = True
            self.get_logger().warning(f'no dough pose for {self.p["dough_timeout"]} s: holding the last valid frames')
        t = self.movement.advance(now, driver_alive=True)
        h = self.period
        try:
            means, covs = self._retrieve(np.array([t, min(t + h, self.movement.duration + h)]))
            stiffness = self.policy.stiffness(covs[0])
            z_floor = self.frames.position[2] + self.p['pin_radius'] - self.p['max_penetration']
            # The speed bound uses the real time since the last command: a late tick may move further.
            dt = min(max(now - self.last_command_time, h), 10 * h) if self.last_attractor is not None else h
            target, velocity, clamped = safe_attractor(
                means[0], (means[1] - means[0]) / h, self.last_attractor, dt=dt,
                max_speed=self.p['max_attractor_speed'], z_floor=z_floor)
            if clamped and not self.clamp_warned:
                self.clamp_warned = True
                self.get_logger().warning(f'retrieved path below the rolling height at t={t:.2f} s: attractor '
                                          f'held at z >= {z_floor:.3f} m (pin_radius - max_penetration above the dough)')
            msg = encode_impedance(target, tool_orientation(self.frames.rotation), stiffness, velocity)
        except ValueError as exc:
            self.get_logger().error(f'no valid command at t={t:.3f} s ({exc}): robot told to hold')
            self._finish('error: ' + str(exc))
            return
        self.last_attractor = target
        self.last_command_time = now
        self.pub_command.publish(msg)
        if self.movement.done:
            self.get_logger().info(f'movement done ({self.movement.duration:.2f} s)')
            self._finish('done')


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    if handle_help(argv, 'reproducer', __doc__.split('\n\n')[0], PARAMETERS):
        return 0
    rclpy.init(args=argv)
    node = None
    try:
        try:
            node = Reproducer()
        except ValueError as exc:
            rclpy.logging.get_logger('reproducer').fatal(f'invalid parameters: {exc}')
            return 2
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
