"""``reproducer``: real-time reproduction of a task-parameterized skill.

Loads a model (``model_path`` and/or the trainer's ``/tp_gmm/model`` topic) whose task frames
are the configured ones (``frame_names``/``frame_topics``; position-only models and pose
models), follows every frame read from a topic, republishes the Eq. 5 products whenever a
frame moves, and on ``/reproducer/start`` runs the movement from where the robot is: at
``control_rate`` it advances time, follows the configured retrieval (by default a plan that
tracks the published products with the attractor's dynamics and speed bound, re-planned
when a frame moves) and commands the robot's impedance controller (attractor and
feed-forward velocity from the plan, stiffness = scaled, clipped precision, orientation
retrieved or from a frame's axes). The logic lives
in :mod:`tp_gmm_nodes.reproduction` and :mod:`tp_gmm_runtime.messages`; this file wires it to
ROS.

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
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

# The 'lqt' plans' banded solver: the core imports it where a plan is first solved, which
# took 1.4-1.8 s on a loaded host inside the first start; the node pays it at start-up.
import scipy.linalg  # noqa: F401
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from tp_gmm_core import load_model
from tp_gmm_runtime import qos
from tp_gmm_runtime.messages import (
    decode_steering,
    encode_impedance_v2,
    encode_products,
    mixture_markers,
    path_message,
    pose_to_arrays,
    stamp_to_seconds,
    steering_markers,
)
from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node

from .planning import BackgroundPlanner
from .reproduction import (
    Event,
    MovementController,
    ReproducerConfig,
    ServedModel,
    TaskFrames,
    ToolOrientation,
    check_model,
    frame_products,
    make_retriever,
    model_duration,
    plan_start,
    retrieval_mismatch,
)
from .scheduling import set_realtime_priority
from .steering import RunTimeSteering, Steering

__all__ = ['TEST_VISUALISATION_DELAY', 'Reproducer', 'main']

TEST_VISUALISATION_DELAY = 'TP_GMM_TEST_VISUALISATION_DELAY'
"""Test-only hook: seconds every visualisation update sleeps (a slow visualisation)."""


class Reproducer(ConfiguredNode, name='reproducer', config=ReproducerConfig):
    """Wires the reproduction logic to topics, services and a control timer; visualises in a
    thread of its own."""

    def wire(self, c: ReproducerConfig) -> None:
        self.frames = TaskFrames(position_threshold=c.position_threshold,
                                 angle_threshold=math.radians(c.angle_threshold_deg),
                                 frames=c.frames)
        self.model: Any = None
        self.served: ServedModel | None = None
        self.model_problem = ''                # why the last model offered was refused
        self.pending_model: Any = None
        self.products: Any = None              # the current frames' products (TP-GMM, PoseTPGMM)
        self.retriever: Any = None             # the served model's retrieval (products, path)
        self.frames_stamp = 0.0
        self.controller: MovementController | None = None
        self.tool_position: np.ndarray | None = None
        self.tool_orientation: np.ndarray | None = None
        self.last_tool_pose = -math.inf
        self.last_frame_poses: dict[str, float] = {}
        self.status_text = ''
        self._rejected_logged: dict[str, float] = {}
        self._products_lock = threading.Lock()    # one products computation at a time, in order
        self.steering = RunTimeSteering(self.frames.names, c.base_frame)
        self._test_delay = float(os.environ.get(TEST_VISUALISATION_DELAY, '0') or 0)
        self._create_outputs(c)
        self._create_inputs(c)
        self._start_visualisation()
        if c.model_path:
            self._load_file(Path(c.model_path))
        if c.realtime_priority:
            self._realtime(c.realtime_priority)
        if self.model is not None or not self.model_problem:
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
        self.pub_steering = self.create_publisher(String, '~/steering', qos.LATCHED)

    def _create_inputs(self, c: ReproducerConfig) -> None:
        self.create_subscription(UInt8MultiArray, c.model_topic, self._on_model, qos.LATCHED)
        for spec in self.frames.pose_frames:
            self.create_subscription(PoseStamped, spec.topic, partial(self._on_frame, spec.name),
                                     qos.LATEST)
        if c.frame_status_topic:
            self.create_subscription(String, c.frame_status_topic, self._on_frame_status,
                                     qos.LATCHED)
        self.create_subscription(PoseStamped, c.tool_pose_topic, self._on_tool_pose, qos.LATEST)
        self.create_subscription(String, '~/steer', self._on_steer, qos.RELIABLE)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.create_timer(c.period, self._on_tick)

    def _start_visualisation(self) -> None:
        # Re-plans of a moving frame in a thread of their own: they cost milliseconds and must
        # not delay the products or the control ticks on the executor thread.
        self.planner = BackgroundPlanner()
        self._visual_due = threading.Event()
        self._closing = threading.Event()
        self._visual_thread = threading.Thread(target=self._visualise_loop,
                                               name='visualisation', daemon=True)
        self._visual_thread.start()

    def close(self) -> None:
        """Stop the planning and visualisation threads (before the node and its publishers
        go)."""
        self._closing.set()
        self._visual_due.set()
        self.planner.close()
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
            served = check_model(model, self.config)
        except ValueError as exc:
            self._refuse('model_path', exc, f'; waiting for {self.config.model_topic}')
            return
        self._accept_model(model, served, f'file {path}')

    def _refuse(self, origin: str, exc: Exception, then: str = '') -> None:
        """A model that cannot be served: one line in the log, the status and start answers.

        ``origin`` is ``'model_path'`` or the model topic.
        """
        source = origin if origin == 'model_path' else f'the model from {origin}'
        self.model_problem = f'{source} was refused: {exc}'
        self.get_logger().error(f'rejected {source}: {exc}{then}')
        if self.model is None:
            self._status(f'idle: model refused: {exc}')

    # ----------------------------------------------------------------- model
    def _accept_model(self, model: Any, served: ServedModel, origin: str) -> None:
        if self.controller is not None:
            self.pending_model = (model, served, origin)
            self.get_logger().info(f'new model from {origin}: applied when the current '
                                   'movement ends')
            return
        self.model, self.served, self.model_problem = model, served, ''
        self.retriever = make_retriever(model, self.config)    # products and the path shown
        self.get_logger().info(f'model from {origin}: {model.model_type}, K={model.dims[0]}, '
                               f'duration {self._duration():.2f} s, '
                               f'{self.retriever.description}, '
                               f'P={model.dims[1]} ({", ".join(self.frames.names)}), '
                               f'orientation {served.orientation}')
        mismatch = retrieval_mismatch(model, self.config.retrieval)
        if mismatch:
            self.get_logger().warning(f'model from {origin}: {mismatch}')
        self._publish_products()
        self._status('idle: model loaded')

    def _on_model(self, msg: UInt8MultiArray) -> None:
        try:
            model = load_model(bytes(msg.data))
            served = check_model(model, self.config)
        except ValueError as exc:
            self._refuse(self.config.model_topic, exc)
            return
        self._accept_model(model, served, self.config.model_topic)

    def _duration(self) -> float:
        return self.config.duration if self.config.duration > 0 else model_duration(self.model)

    # ---------------------------------------------------------------- frames
    def _on_frame(self, name: str, msg: PoseStamped) -> None:
        position, quaternion = pose_to_arrays(msg)
        base = self.config.base_frame
        if msg.header.frame_id and msg.header.frame_id != base:
            self.get_logger().warning(f'{name} pose in frame {msg.header.frame_id!r}, '
                                      f'expected {base!r}: ignored', throttle_duration_sec=2.0)
            return
        try:
            moved = self.frames.update(position, quaternion, name)
        except ValueError as exc:
            self._log_rejected_pose(name, str(exc))
            return
        self.last_frame_poses[name] = self._now()
        if moved:
            self.frames_stamp = stamp_to_seconds(msg.header.stamp)
            self._publish_products()

    def _log_rejected_pose(self, name: str, reason: str) -> None:
        """Log a rejected pose of frame ``name`` at most once a second per kind of problem.

        rclpy's throttle is per call site: a burst of different bad poses (NaN, then a non-unit
        quaternion) would log only the first reason. The kind is the reason without its numbers.
        """
        kind = name + re.sub(r'\[[^\]]*\]|[-+]?\d[\d.e+-]*|\b(nan|inf)\b', '#', reason)
        now = time.monotonic()
        if now - self._rejected_logged.get(kind, -math.inf) >= 1.0:
            self._rejected_logged[kind] = now
            self.get_logger().warning(f'rejected {name} pose: {reason}; keeping the '
                                      'last valid frames')

    def _on_frame_status(self, msg: String) -> None:
        if msg.data.startswith('lost'):
            held = 'holding the last valid frames' if self.frames.ready else 'no frames yet'
            self.get_logger().warning(f'detector reports {msg.data!r}: {held}')

    def _publish_products(self) -> None:
        """Eq. 5 products for the current frames, published at once (from either thread).

        The markers and the planned path follow in the visualisation thread: they cost
        milliseconds and must not delay the products or the control loop.
        """
        with self._products_lock:
            retriever, frames = self.retriever, self.frames.current
            if retriever is None or frames is None:
                return
            mix = frame_products(retriever, frames)        # the tick and the path reuse them
            if mix is not None:
                kind = self.served.kind if self.served is not None else 'position'
                self.pub_products.publish(encode_products(mix.weights, mix.means,
                                                          mix.covariances,
                                                          frames_stamp=self.frames_stamp,
                                                          frames_seq=frames.seq,
                                                          n_frames=len(frames.A), kind=kind))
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
            if self._visual_due.is_set():
                # Frames moved meanwhile: start right after the next products instead, in the
                # gap before the next frame set. An update holds the GIL ~3 ms (a pose
                # model); started at any moment it delayed the products of ~3 % of frame
                # sets (p99 at 100 poses/s 5.6-6.0 ms, 3.2-3.8 ms without it). Frames that
                # stopped moving are shown one period later.
                self._visual_due.clear()
                self._visual_due.wait(period)
                self._visual_due.set()

    def _visualise(self) -> None:
        model, frames, products = self.model, self.frames.current, self.products
        if model is None or frames is None:
            return
        if self._test_delay > 0:
            time.sleep(self._test_delay)
        stamp = self.get_clock().now().to_msg()
        base = self.config.base_frame
        if products is not None:
            markers = mixture_markers(products.weights, products.means, products.covariances,
                                      frame_id=base, stamp=stamp)
            markers.markers.extend(steering_markers(*self.steering.markers(frames.A, frames.b),
                                                    frame_id=base, stamp=stamp).markers)
            self.pub_markers.publish(markers)
        t = np.linspace(0.0, self._duration(), self.config.path_steps)
        controller = self.controller
        # GMR over the path once: the orientations shown and the attractor path share it.
        shown = make_retriever(model, self.config).reference.path(
            t, frames.A, frames.b, products=frame_products(self.retriever, frames))
        path, quaternions = shown.positions, shown.orientations
        if controller is not None:           # the path the attractor follows, blend included
            same = controller.retrieval.model is model    # else a movement started meanwhile
            path = controller.planned_path(t, frames, retrieved=path if same else None)
        tool = ToolOrientation.of(self.config, self.served)
        if tool.source == 'model':
            orientation = quaternions
        else:
            orientation = tool.quaternion(frames, None)
        self.pub_path.publish(path_message(path, orientation, frame_id=base, stamp=stamp))

    # ---------------------------------------------------------------- driver
    def _on_tool_pose(self, msg: PoseStamped) -> None:
        self.tool_position, self.tool_orientation = pose_to_arrays(msg)
        self.last_tool_pose = self._now()

    # -------------------------------------------------------------- services
    def _start_problem(self, now: float) -> str | None:
        c = self.config
        if self.model is None:
            if self.model_problem:
                return f'no model loaded ({self.model_problem})'
            return 'no model loaded (set model_path or call /trainer/train)'
        if not self.frames.ready:
            missing = self.frames.missing()
            return 'no valid ' + ', '.join(f'{f.name} frame received on {f.topic}'
                                            for f in missing)
        if now - self.last_tool_pose >= c.driver_timeout:
            return f'the robot driver is silent (no {c.tool_pose_topic} for {c.driver_timeout} s)'
        return None

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        now = self._now()
        c = self.config
        frames = self.frames.current
        problem = self._start_problem(now)
        if problem is None and frames is not None:
            duration = self._duration()
            retrieval = make_retriever(self.model, c, duration=duration)   # this movement's
            tool = ToolOrientation.of(c, self.served)
            try:
                self._steer_new(retrieval, (self.steering.vias, self.steering.regions))
                plan = plan_start(retrieval, frames, self.tool_position, c, duration,
                                  orientation=self.tool_orientation, tool=tool)
                controller = MovementController(c, duration, now, retrieval, plan, tool,
                                                planner=self.planner)
                controller.prepare(frames)       # a plan is made here, not in the first tick
            except ValueError as exc:
                problem = str(exc)
            else:
                return self._started(response, controller, frames)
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
        # Staleness counts from the start: a frame that was still when the movement started
        # is reported only if it stays silent for frame_timeout from then on.
        self.last_frame_poses = {f.name: controller.start for f in self.frames.pose_frames}
        self._visual_due.set()                   # the planned path with the start blend
        self.pub_mode.publish(String(data='impedance'))
        response.success = True
        response.message = (f'started: {controller.duration:.2f} s movement, '
                            f'{self.model.model_type} K={self.model.dims[0]}, '
                            f'{controller.retrieval.description}, {frames.describe()}; '
                            f'{plan.summary()}')
        self.get_logger().info(response.message)
        self._status('moving')
        return response

    # -------------------------------------------------------------- steering
    def _on_steer(self, msg: String) -> None:
        """Via-points and keep-out regions at run time: taken (the movement re-planned now)
        or refused with one line, the movement unchanged; the answer on ``~/steering``."""
        try:
            proposal = self.steering.proposal(decode_steering(msg.data))
            if self.controller is not None:
                frames = self.frames.current
                assert frames is not None, 'a movement runs only with frames'
                self.controller.steer(frames, tuple(proposal[0].values()),
                                      tuple(proposal[1].values()))
            elif self.model is not None:       # checked now, planned at the next start
                self._steer_new(make_retriever(self.model, self.config,
                                               duration=self._duration()), proposal)
        except ValueError as exc:
            answer = f'steering refused: {exc}; unchanged: {self.steering.describe()}'
            self.get_logger().warning(answer)
        else:
            self.steering.commit(proposal)
            answer = f'steering: {self.steering.describe()}'
            self.get_logger().info(answer)
            self._visual_due.set()
        self.pub_steering.publish(String(data=answer))

    def _steer_new(self, retrieval: Any, steering: Steering) -> None:
        """Give a new retrieval the steering (ValueError: one it cannot take)."""
        if not (steering[0] or steering[1]):
            return
        if not hasattr(retrieval, 'steer'):
            raise ValueError(f'retrieval {self.config.retrieval} cannot be steered (set '
                             'retrieval:=lqt)')
        retrieval.steer(via_points=tuple(steering[0].values()),
                        keep_out=tuple(steering[1].values()))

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
            model, served, origin = self.pending_model
            self.pending_model = None
            self._accept_model(model, served, origin)

    # ----------------------------------------------------------- control tick
    def _on_tick(self) -> None:
        if self.controller is None:
            return
        tick = self.controller.tick(self._now(), frames=self.frames,
                                    last_tool_pose=self.last_tool_pose,
                                    last_frame_poses=self.last_frame_poses)
        if tick.command is not None:
            cmd = tick.command
            self.pub_command.publish(encode_impedance_v2(
                cmd.position, cmd.quaternion, cmd.stiffness, cmd.rotational_stiffness,
                cmd.velocity, cmd.angular_velocity, cmd.damping_ratio))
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
