"""``reproducer``: real-time reproduction of a task-parameterized skill.

Loads a model (``model_path`` and/or the trainer's ``/tp_gmm/model`` topic), follows the
dough frame, republishes the Eq. 5 products whenever the frame moves, and on
``/reproducer/start`` runs the movement from where the robot is: at ``control_rate`` it
advances time, runs GMR in the configured retrieval order and commands the robot's
impedance controller (attractor = retrieved mean plus the start blend, stiffness = scaled,
clipped precision). The logic lives in :mod:`tp_gmm_nodes.reproduction` and
:mod:`tp_gmm_nodes.messages`; this file wires it to ROS.

The visualisation (markers, planned path: milliseconds of Python) runs in a thread of its
own, so it never delays the products or the control loop, which share the executor thread
(each callback there takes well under a millisecond).
"""
from __future__ import annotations

import math
import os
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from tp_gmm_core import load_model

from . import qos
from .messages import (
    encode_impedance,
    encode_products,
    mixture_markers,
    path_message,
    pose_to_arrays,
    stamp_to_seconds,
)
from .node_runtime import ConfiguredNode, run_node
from .reproduction import (
    Event,
    MovementController,
    ReproducerConfig,
    Retrieval,
    TaskFrames,
    check_model,
    model_duration,
    order_mismatch,
    plan_start,
    tool_orientation,
)
from .scheduling import set_realtime_priority

__all__ = ['TEST_VISUALISATION_DELAY', 'Reproducer', 'main']

TEST_VISUALISATION_DELAY = 'TP_GMM_TEST_VISUALISATION_DELAY'
"""Test-only hook: seconds every visualisation update sleeps (a slow visualisation)."""


class Reproducer(ConfiguredNode):
    """Wires the reproduction logic to topics, services and a control timer; visualises in a
    thread of its own."""

    NAME = 'reproducer'
    CONFIG = ReproducerConfig

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        c: ReproducerConfig = self.config
        self.frames = TaskFrames(position_threshold=c.position_threshold,
                                 angle_threshold=math.radians(c.angle_threshold_deg))
        self.model: Any = None
        self.pending_model: Any = None
        self.products: Any = None              # GaussianMixture for the current frames (TP-GMM)
        self.frames_stamp = 0.0
        self.controller: MovementController | None = None
        self.tool_position: np.ndarray | None = None
        self.tool_orientation: np.ndarray | None = None
        self.last_tool_pose = -math.inf
        self.last_dough_pose = -math.inf
        self.status_text = ''
        self._rejected_logged: dict[str, float] = {}
        self._products_lock = threading.Lock()    # one products computation at a time, in order
        self._test_delay = float(os.environ.get(TEST_VISUALISATION_DELAY, '0') or 0)
        self._create_outputs(c)
        self._create_inputs(c)
        self._start_visualisation()
        if c.model_path:
            self._load_file(Path(c.model_path))
        if c.realtime_priority:
            self._realtime(c.realtime_priority)
        self._status('idle: ' + ('model loaded' if self.model else 'waiting for a model'))
        self.get_logger().info(f'ready: {self.status_text}; call ~/start to move')

    def _create_outputs(self, c: ReproducerConfig) -> None:
        self.pub_products = self.create_publisher(Float64MultiArray, '/tp_gmm/products',
                                                  qos.LATCHED)
        self.pub_markers = self.create_publisher(MarkerArray, '/tp_gmm/markers', qos.LATCHED)
        self.pub_path = self.create_publisher(PathMsg, '/tp_gmm/path', qos.LATCHED)
        self.pub_command = self.create_publisher(Float64MultiArray, c.command_topic, qos.RELIABLE)
        self.pub_mode = self.create_publisher(String, c.mode_topic, qos.RELIABLE)
        self.pub_status = self.create_publisher(String, '~/status', qos.LATCHED)

    def _create_inputs(self, c: ReproducerConfig) -> None:
        self.create_subscription(UInt8MultiArray, c.model_topic, self._on_model, qos.LATCHED)
        self.create_subscription(PoseStamped, c.dough_pose_topic, self._on_dough, qos.LATEST)
        self.create_subscription(String, c.dough_status_topic, self._on_dough_status, qos.LATCHED)
        self.create_subscription(PoseStamped, c.tool_pose_topic, self._on_tool_pose, qos.LATEST)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.create_timer(c.period, self._on_tick)

    def _start_visualisation(self) -> None:
        self._visual_due = threading.Event()
        self._closing = threading.Event()
        self._visual_thread = threading.Thread(target=self._visualise_loop,
                                               name='visualisation', daemon=True)
        self._visual_thread.start()

    def close(self) -> None:
        """Stop the visualisation thread (before the node and its publishers go)."""
        self._closing.set()
        self._visual_due.set()
        self._visual_thread.join(timeout=5.0)

    def _realtime(self, priority: int) -> None:
        try:
            n = set_realtime_priority(priority)
        except OSError as exc:
            self.get_logger().warning(f'realtime_priority {priority} not applied ({exc}); '
                                      'running with ordinary scheduling')
            return
        self.get_logger().info(f'real-time scheduling: SCHED_FIFO priority {priority} on '
                               f'{n} threads')

    # ---------------------------------------------------------------- helpers
    def _now(self) -> float:
        if self.config.use_clock == 'wall':
            return time.monotonic()
        return self.get_clock().now().nanoseconds * 1e-9

    def _status(self, text: str) -> None:
        if text != self.status_text:
            self.status_text = text
            self.pub_status.publish(String(data=text))

    def _log(self, event: Event) -> None:
        # rclpy ties a severity to each call site: one call per severity.
        logger = self.get_logger()
        if event.level == 'error':
            logger.error(event.text)
        elif event.level == 'warning':
            logger.warning(event.text)
        else:
            logger.info(event.text)
        if event.status is not None:
            self._status(event.status)

    def _load_file(self, path: Path) -> None:
        try:
            model = load_model(path)
            check_model(model)
        except ValueError as exc:
            self.get_logger().error(f'rejected model_path: {exc}; waiting for '
                                    f'{self.config.model_topic}')
            return
        self._accept_model(model, f'file {path}')

    # ----------------------------------------------------------------- model
    def _accept_model(self, model: Any, origin: str) -> None:
        if self.controller is not None:
            self.pending_model = (model, origin)
            self.get_logger().info(f'new model from {origin}: applied when the current '
                                   'movement ends')
            return
        self.model = model
        retrieval = Retrieval(model, self.config.retrieval_order)
        self.get_logger().info(f'model from {origin}: {model.model_type}, K={model.dims[0]}, '
                               f'duration {self._duration():.2f} s, {retrieval.description}')
        mismatch = order_mismatch(model, self.config.retrieval_order)
        if mismatch:
            self.get_logger().warning(f'model from {origin}: {mismatch}')
        self._publish_products()
        self._status('idle: model loaded')

    def _on_model(self, msg: UInt8MultiArray) -> None:
        try:
            model = load_model(bytes(msg.data))
            check_model(model)
        except ValueError as exc:
            self.get_logger().error(f'rejected the model from {self.config.model_topic}: {exc}')
            return
        self._accept_model(model, self.config.model_topic)

    def _duration(self) -> float:
        return self.config.duration if self.config.duration > 0 else model_duration(self.model)

    # ---------------------------------------------------------------- frames
    def _on_dough(self, msg: PoseStamped) -> None:
        position, quaternion = pose_to_arrays(msg)
        base = self.config.base_frame
        if msg.header.frame_id and msg.header.frame_id != base:
            self.get_logger().warning(f'dough pose in frame {msg.header.frame_id!r}, '
                                      f'expected {base!r}: ignored', throttle_duration_sec=2.0)
            return
        try:
            moved = self.frames.update(position, quaternion)
        except ValueError as exc:
            self._log_rejected_pose(str(exc))
            return
        self.last_dough_pose = self._now()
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
            self.get_logger().warning(f'rejected dough pose: {reason}; keeping the '
                                      'last valid frames')

    def _on_dough_status(self, msg: String) -> None:
        if msg.data.startswith('lost'):
            held = 'holding the last valid frames' if self.frames.ready else 'no frames yet'
            self.get_logger().warning(f'detector reports {msg.data!r}: {held}')

    def _publish_products(self) -> None:
        """Eq. 5 products for the current frames, published at once (from either thread).

        The markers and the planned path follow in the visualisation thread: they cost
        milliseconds and must not delay the products or the control loop.
        """
        with self._products_lock:
            model, frames = self.model, self.frames.current
            if model is None or frames is None:
                return
            if hasattr(model, 'product'):
                mix = model.product(frames.A, frames.b, validate=False)
                self.pub_products.publish(encode_products(mix.weights, mix.means,
                                                          mix.covariances,
                                                          frames_stamp=self.frames_stamp,
                                                          frames_seq=frames.seq))
                self.products = mix
            else:
                self.products = None
        self._visual_due.set()

    def _visualise_loop(self) -> None:
        """Markers and planned path when due, at most ``visualisation_rate`` times a second."""
        period = 1.0 / self.config.visualisation_rate
        while True:
            self._visual_due.wait()
            if self._closing.is_set():
                return
            self._visual_due.clear()
            try:
                self._visualise()
            except Exception as exc:        # a failed update is logged; the next one may work
                self.get_logger().error(f'visualisation update failed: '
                                        f'{type(exc).__name__}: {exc}')
            if self._closing.wait(period):
                return

    def _visualise(self) -> None:
        model, frames, products = self.model, self.frames.current, self.products
        if model is None or frames is None:
            return
        if self._test_delay > 0:
            time.sleep(self._test_delay)
        stamp = self.get_clock().now().to_msg()
        base = self.config.base_frame
        if products is not None:
            self.pub_markers.publish(mixture_markers(products.weights, products.means,
                                                     products.covariances, frame_id=base,
                                                     stamp=stamp))
        t = np.linspace(0.0, self._duration(), self.config.path_steps)
        controller = self.controller
        if controller is not None:           # the path the attractor follows, blend included
            path = controller.planned_path(t, frames)
        else:
            path, _ = Retrieval(model, self.config.retrieval_order).path(t, frames)
        self.pub_path.publish(path_message(path, tool_orientation(frames.rotation),
                                           frame_id=base, stamp=stamp))

    # ---------------------------------------------------------------- driver
    def _on_tool_pose(self, msg: PoseStamped) -> None:
        self.tool_position, self.tool_orientation = pose_to_arrays(msg)
        self.last_tool_pose = self._now()

    # -------------------------------------------------------------- services
    def _start_problem(self, now: float) -> str | None:
        c = self.config
        if self.model is None:
            return 'no model loaded (set model_path or call /trainer/train)'
        if not self.frames.ready:
            return f'no valid dough frame received on {c.dough_pose_topic}'
        if now - self.last_tool_pose >= c.driver_timeout:
            return f'the robot driver is silent (no {c.tool_pose_topic} for {c.driver_timeout} s)'
        return None

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        now = self._now()
        c = self.config
        frames = self.frames.current
        problem = self._start_problem(now)
        if problem is None and frames is not None:
            retrieval = Retrieval(self.model, c.retrieval_order)
            duration = self._duration()
            try:
                plan = plan_start(retrieval, frames, self.tool_position, c, duration,
                                  orientation=self.tool_orientation)
            except ValueError as exc:
                problem = str(exc)
            else:
                return self._started(response, MovementController(c, duration, now, retrieval,
                                                                  plan), frames)
        response.success, response.message = False, f'cannot start: {problem}'
        self.get_logger().warning(response.message)
        return response

    def _started(self, response: Trigger.Response, controller: MovementController,
                 frames: Any) -> Trigger.Response:
        plan = controller.plan
        assert plan is not None
        for event in plan.events:
            self._log(event)
        self.controller = controller
        self.last_dough_pose = controller.start
        self._visual_due.set()                   # the planned path with the start blend
        self.pub_mode.publish(String(data='impedance'))
        p = frames.position
        response.success = True
        response.message = (f'started: {controller.duration:.2f} s movement, '
                            f'{self.model.model_type} K={self.model.dims[0]}, '
                            f'{controller.retrieval.description}, dough at '
                            f'({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}); {plan.summary()}')
        self.get_logger().info(response.message)
        self._status('moving')
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was_moving = self.controller is not None
        self._finish('stopped' if was_moving else 'idle')
        response.success = True
        response.message = ('stopped; robot told to hold' if was_moving
                            else 'nothing was moving; robot told to hold')
        return response

    def _finish(self, status: str) -> None:
        self.controller = None
        self.pub_mode.publish(String(data='hold'))
        self._status(status)
        if self.pending_model is not None:
            model, origin = self.pending_model
            self.pending_model = None
            self._accept_model(model, origin)

    # ----------------------------------------------------------- control tick
    def _on_tick(self) -> None:
        if self.controller is None:
            return
        tick = self.controller.tick(self._now(), frames=self.frames,
                                    last_tool_pose=self.last_tool_pose,
                                    last_dough_pose=self.last_dough_pose)
        if tick.command is not None:
            cmd = tick.command
            self.pub_command.publish(encode_impedance(cmd.position, cmd.quaternion, cmd.stiffness,
                                                      cmd.velocity))
        for event in tick.events:
            self._log(event)
        if tick.finished is not None:
            self._finish(tick.finished)


SWITCH_INTERVAL = 0.0005
"""Seconds a Python thread may hold the GIL while another waits (CPython's default: 0.005):
the executor thread waits at most this long for the visualisation thread."""


def main(args: list[str] | None = None) -> int:
    sys.setswitchinterval(SWITCH_INTERVAL)
    return run_node(Reproducer, args=args, summary=__doc__)


if __name__ == '__main__':
    sys.exit(main())
