"""Frame-to-products latency of the reproducer (a benchmark: prints figures, asserts nothing).

Starts a ``reproducer`` process on its own DDS domain with a model trained on synthetic
demonstrations, publishes frame poses that move a little every time (so every pose must
produce new Eq. 5 products), and measures, on the receiving side, the time from a pose's
stamp to the arrival of the products computed for it (``/tp_gmm/products`` carries that
stamp in ``data[0]``). Also reports how many poses were served (with a depth-1 subscription
the reproducer skips stale poses instead of building a backlog), the latency at the start
and at the end of the run (a growing backlog would show as a growing latency), and whether
the last products are those of the last pose. In this process it then times what the node's
executor thread does with the served retrieval (default ``'lqt'``; ``--param retrieval=...``):
one Eq. 5 product, one control tick on the same products, one control tick right after a
frame moved (``'lqt'`` re-plans the rest of the movement from the last command), and one new
frame set as the node takes it.

    python benchmarks/bench_reproducer.py --rate 1000 --seconds 30
    python benchmarks/bench_reproducer.py --rate 100 --seconds 20 --load 2
    python benchmarks/bench_reproducer.py --task place --rate 1000 --seconds 30
    python benchmarks/bench_reproducer.py --rate 100 --seconds 20 --moving --live-view 2

``--task dough`` (default): a TP-GMM (K = 6, P = 2, D = 4) of the dough task, the dough pose
moving. ``--task place``: a :class:`~tp_gmm_core.PoseTPGMM` (K = 12, P = 3, D = 8, orientation
learned) of :mod:`tp_gmm_core.tasks.approach_place`, the reproducer configured for its frames
(robot fixed, object and target on their own topics); the poses alternate between the object
and the target, each moving every time it is published.

``--load N`` runs N busy processes (a Python loop each, default scheduling) from before the
first pose to the end of the run: a machine whose cores are all taken by other work.
``--moving`` also prints the reproducer's tick: the intervals between its impedance commands,
from their DDS publication times. ``--live-view N`` makes N pairs of runs, without and then
with a ``live_view`` process and a Foxglove client connected to it and subscribed to every
channel: the latency and the tick with and without the view.

:func:`run` does the same and returns a :class:`BenchResult` (the fault suite's load test
uses it and checks the functional properties; the figures are only printed).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tp_gmm_nodes.launching import NODE_ENVIRONMENT
from tp_gmm_nodes.task_layout import POSE_DIMS, FrameSpec, TaskLayout

__all__ = ['TASKS', 'BenchResult', 'BenchTask', 'InProcessCosts', 'busy_processes',
           'in_process_costs', 'main', 'parse_params', 'pose_of', 'run']

# Longest wait (s) for the products of a given pose (the warm-up's, the last one's): events
# with a deadline fit for a loaded host, not a fixed sleep.
WAIT_FOR_PRODUCTS = 30.0
# Products that arrive later than this (s) after the last pose was sent are not counted in the
# latency figures: they measure how long a starved measuring process takes to drain its queue,
# not the reproducer (the figures before the wait above counted the same 1 s).
RECORD_GRACE = 1.0


def _train_model(path: Path) -> None:
    from tp_gmm_core import TPGMM
    from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo
    rng = np.random.default_rng(0)
    doughs = [
        Dough(0.55, -0.12, 0.3),
        Dough(0.65, 0.10, -0.5),
        Dough(0.50, 0.15, 1.0),
        Dough(0.70, -0.05, 0.0),
    ]
    X, A, b, lengths = dataset_from_demos([dough_rolling_demo(d, rng=rng,
                                                              rate=25) for d in doughs])
    TPGMM(6).fit(X, A, b, lengths=lengths).save(path, training={'t_max': 8.0})


def pose_of(i: int) -> tuple[float, float]:
    """(x, yaw) of the i-th published pose: 2 mm and 0.6 deg apart, beyond the reproducer's
    thresholds."""
    return 0.5 + 0.002 * (i % 100), -0.3 + 0.01 * (i % 60)


def _train_place_model(path: Path) -> None:
    from tp_gmm_core import PoseTPGMM
    from tp_gmm_core.tasks import (
        approach_place_demo,
        demonstration_place_situations,
        place_dataset_from_demos,
    )
    rng = np.random.default_rng(0)
    demos = [approach_place_demo(s, rng=rng, rate=20)
             for s in demonstration_place_situations(rng, 6)]
    X, A, b, lengths = place_dataset_from_demos(demos)
    model = PoseTPGMM(12, covariance_type='time_coupled').fit(X, A, b, lengths=lengths)
    model.save(path, training={'task': TaskLayout(_PLACE_FRAMES, POSE_DIMS).to_header(),
                               't_max': 10.0})


def _yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def _dough_pose(i: int) -> tuple[str, np.ndarray, np.ndarray]:
    x, yaw = pose_of(i)
    return '/dough/pose', np.array([x, 0.0, 0.02]), _yaw_quaternion(yaw)


def _place_pose(i: int) -> tuple[str, np.ndarray, np.ndarray]:
    """Even poses move the object, odd ones the target (each 2 mm and 0.6 deg per step)."""
    x, yaw = pose_of(i // 2)
    if i % 2 == 0:
        return '/place/object', np.array([x, 0.25, 0.03]), _yaw_quaternion(yaw)
    return '/place/target', np.array([x, -0.25, 0.03]), _yaw_quaternion(-yaw)


def _dough_frames(n: int) -> tuple[np.ndarray, np.ndarray]:
    from tp_gmm_core.tasks import Dough, task_frames
    x, yaw = pose_of(n - 1)
    A, b = task_frames(Dough(x, 0.0, yaw), 1)
    return A[0], b[0]


def _place_frames(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The frames after the first ``n`` poses: the last object and the last target pose."""
    from tp_gmm_core.frames import pose_frame, robot_frame
    last = {topic: (p, q) for topic, p, q in (_place_pose(i) for i in range(max(0, n - 2), n))}
    frames = [robot_frame(4)] + [pose_frame(*last[f.topic]) for f in _PLACE_FRAMES[1:]]
    return np.stack([a for a, _ in frames]), np.stack([v for _, v in frames])


@dataclass(frozen=True)
class BenchTask:
    """A task the benchmark serves: how to train its model, the reproducer's parameters for
    it, the i-th pose to publish (topic, position, quaternion) and the frames after n poses."""

    name: str
    train: Any
    params: dict[str, Any]
    pose: Any
    frames: Any
    description: str


_PLACE_FRAMES = (FrameSpec('robot', ''), FrameSpec('object', '/place/object'),
                 FrameSpec('target', '/place/target'))
"""The approach-and-place task's frames as the benchmark configures the reproducer."""


def _tasks() -> dict[str, BenchTask]:
    from tp_gmm_core.retrieval.lqt import HANDOVER_CONTROL_WEIGHT
    place_params = {'frame_names': [f.name for f in _PLACE_FRAMES],
                    'frame_topics': [f.topic for f in _PLACE_FRAMES],
                    'frame_modes': [f.mode for f in _PLACE_FRAMES],
                    'orientation_frame': '', 'floor_frame': '', 'frame_status_topic': '',
                    'lqt_control_weight': HANDOVER_CONTROL_WEIGHT}     # as place_task.yaml
    return {
        'dough': BenchTask('dough', _train_model, {}, _dough_pose, _dough_frames,
                           'TP-GMM K=6, P=2, D=4, the dough moving'),
        'place': BenchTask('place', _train_place_model, place_params, _place_pose,
                           _place_frames, 'PoseTPGMM K=12, P=3, D=8, object and target moving'),
    }


TASKS = _tasks()
"""The benchmark's tasks by name (``--task``)."""


@dataclass
class BenchResult:
    """What one run measured. Times in seconds unless the name says ms."""

    rate: float
    seconds: float
    task: str
    load: int
    moving: bool
    n_poses: int
    sent_for: float
    latency_ms: np.ndarray = field(repr=False)          # per products message, in arrival order
    arrival: np.ndarray = field(repr=False)             # monotonic arrival time of each
    frames_seq: np.ndarray = field(repr=False)          # the reproducer's frame counter of each
    final_error: float | None  # max |mean - the served products (last pose)|, m
    final_is_last_pose: bool  # the last products carry the last pose's stamp
    alive: bool                                         # the reproducer still runs at the end
    output: str = field(repr=False)
    costs: InProcessCosts | None = None                 # in-process: the executor's work
    tick_ms: np.ndarray | None = field(default=None, repr=False)  # --moving: command intervals
    live_view: str = ''                  # with --live-view: the client's and the view's summary
    steer_ms: np.ndarray | None = field(default=None, repr=False)  # --steer: steer to answer
    n_steer: int = 0                                    # --steer: steering messages sent

    def window(self, first: bool, fraction: float = 0.1) -> np.ndarray:
        """Latencies (ms) of the products that arrived in the first (or last) ``fraction`` of the
        run."""
        if self.arrival.size == 0:
            return self.latency_ms
        t0, t1 = self.arrival[0], self.arrival[-1]
        cut = t0 + fraction * (t1 - t0) if first else t1 - fraction * (t1 - t0)
        return (
            self.latency_ms[self.arrival <= cut] if first else self.latency_ms[self.arrival >= cut]
        )

    def lines(self) -> list[str]:
        out = [f'reproducer frame-to-products latency, task {self.task} '
               f'({TASKS[self.task].description}; {self.rate:.0f} poses/s for '
               f'{self.seconds:.0f} s, {self.n_poses} poses sent in {self.sent_for:.1f} s, '
               f'{self.load} busy {"process" if self.load == 1 else "processes"} beside it'
               + (', a movement running' if self.moving else '') + ')']
        lat = self.latency_ms
        if lat.size:
            out.append(f'  poses answered {lat.size} of {self.n_poses} '
                       f'({100 * lat.size / self.n_poses:.1f} %; '
                       'the rest were superseded by newer poses before being processed)')
            out.append(f'  latency p50 {np.percentile(lat, 50):.2f} ms   '
                       f'p99 {np.percentile(lat, 99):.2f} ms   max {lat.max():.2f} ms')
            head, tail = self.window(True), self.window(False)
            out.append(f'  first 10 % of the run: p50 {np.percentile(head, 50):.2f} ms, '
                       f'p99 {np.percentile(head, 99):.2f} ms; last 10 %: p50 '
                       f'{np.percentile(tail, 50):.2f} ms, p99 {np.percentile(tail, 99):.2f} ms '
                       '(no growing backlog if alike)')
        if self.final_error is not None:
            out.append(f'  last products vs. those served for the last pose: max |mean '
                       f'difference| = {self.final_error:.2e} m '
                       f'({"the last pose" if self.final_is_last_pose else "NOT the last pose"})')
        if self.tick_ms is not None and self.tick_ms.size:
            tick = self.tick_ms
            out.append(f'  reproducer tick (intervals between its commands, as it published '
                       f'them): p50 {np.percentile(tick, 50):.2f} ms   p99 '
                       f'{np.percentile(tick, 99):.2f} ms   max {tick.max():.2f} ms '
                       f'({tick.size} intervals)')
        if self.n_steer:
            got = self.steer_ms if self.steer_ms is not None else np.zeros(0)
            line = (f'  via-point to re-planned movement (a steering message to its answer on '
                    f'/reproducer/steering; the next control tick commands the new plan): '
                    f'{got.size} of {self.n_steer} answered')
            if got.size:
                line += (f', p50 {np.percentile(got, 50):.2f} ms   p99 '
                         f'{np.percentile(got, 99):.2f} ms   max {got.max():.2f} ms')
            out.append(line)
        if self.live_view:
            out.append(f'  live view: {self.live_view}')
        out.append(f'  reproducer still running: {self.alive}')
        if self.costs is not None:
            out.extend(self.costs.lines())
        return out


@dataclass(frozen=True)
class InProcessCosts:
    """What the reproducer's executor thread does, timed in this process (medians, ms).

    ``tick_ms``: one control tick on the same products (:meth:`MovementController.tick`);
    ``replan_ms``: one control tick right after a frame moved, its products already computed
    as the node computes them when the pose comes (``'lqt'``: the re-plan of the rest of the
    movement from the last command; a GMR retrieval: GMR on the new products), with
    ``replan_max_ms`` the largest; ``product_ms``: one Eq. 5 product; ``frame_set_ms``: one
    new frame set as the node takes it (pose check, products, message, then a control tick).
    """

    retrieval: str
    product_ms: float
    tick_ms: float
    replan_ms: float
    replan_max_ms: float
    frame_set_ms: float
    n_ticks: int
    n_replans: int
    blas_threads: str = ''

    def lines(self) -> list[str]:
        return [f'  in this process (OPENBLAS_NUM_THREADS {self.blas_threads}; the node runs '
                f'with {NODE_ENVIRONMENT["OPENBLAS_NUM_THREADS"]}), {self.retrieval}:',
                f'    one control tick on the same products: {self.tick_ms:.3f} ms (median of '
                f'{self.n_ticks})',
                f'    one control tick right after a frame moved (re-plan): '
                f'{self.replan_ms:.3f} ms (median of {self.n_replans}, max '
                f'{self.replan_max_ms:.3f} ms)',
                f'    model.product {self.product_ms:.3f} ms; a new frame set as the node takes '
                f'it (pose check, products, message, a control tick on them) '
                f'{self.frame_set_ms:.3f} ms']


class _Probe:
    """The measuring side: a node that receives the products and the reproducer's status."""

    def __init__(self, context: Any, topics: Any) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64MultiArray, String

        from tp_gmm_runtime import qos
        self.node = rclpy.create_node('bench_reproducer', context=context)
        self.records: list[tuple[float, float, float]] = []   # (arrival, latency s, frames_seq)
        self.last: Any = None
        self.status: list[str] = []
        self.lock = threading.Lock()
        self.arrived = threading.Condition(self.lock)   # products came (see wait_for_products)
        self.node.create_subscription(Float64MultiArray, '/tp_gmm/products', self._on_products,
                                      qos.COLLECT_LATCHED)
        self.node.create_subscription(String, '/reproducer/status',
                                      lambda m: self.status.append(m.data), qos.LATCHED)
        self.pubs = {topic: self.node.create_publisher(PoseStamped, topic, 10)
                     for topic in topics}
        self.commands: list[int] = []          # DDS source timestamps (ns) of the commands
        self.node.create_subscription(Float64MultiArray, '/wam/impedance_command',
                                      self._on_command, qos.COLLECT)
        self.steer_pub = self.node.create_publisher(String, '/reproducer/steer', qos.RELIABLE)
        self.answers: list[tuple[float, str]] = []          # (arrival, steering answer)
        self.node.create_subscription(String, '/reproducer/steering', self._on_answer,
                                      qos.COLLECT_LATCHED)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()

    def _on_products(self, msg: Any) -> None:
        now = self.node.get_clock().now().nanoseconds * 1e-9
        with self.lock:
            self.records.append((time.monotonic(), now - msg.data[0], msg.data[1]))
            self.last = msg
            self.arrived.notify_all()

    def _on_answer(self, msg: Any) -> None:
        with self.lock:
            self.answers.append((time.monotonic(), msg.data))

    def _on_command(self, msg: Any, info: Any) -> None:
        with self.lock:
            self.commands.append(int(info['source_timestamp']))

    def wait_for_products(self, stamp: float, timeout: float) -> bool:
        """Wait until the latest products are those of the pose stamped ``stamp`` (s).

        Returns whether they came within ``timeout`` s: a busy machine may take seconds, so
        the benchmark waits on them instead of sleeping a fixed time.
        """
        with self.arrived:
            return self.arrived.wait_for(
                lambda: self.last is not None and abs(self.last.data[0] - stamp) < 1e-6,
                timeout)

    def publish(self, topic: str, position: Any, quaternion: Any) -> Any:
        """A pose on ``topic`` stamped now; returns the stamp."""
        from tp_gmm_runtime.messages import arrays_to_pose
        stamp = self.node.get_clock().now().to_msg()
        self.pubs[topic].publish(arrays_to_pose(position, quaternion, 'wam_base', stamp))
        return stamp

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def run(rate: float = 100.0, seconds: float = 10.0, *, task: str = 'dough', load: int = 0,
        nice: int = 0, realtime: int = 0, moving: bool = False,
        params: dict[str, Any] | None = None, domain: int | None = None,
        work: Path | None = None, model_path: Path | None = None,
        live_view: bool = False, steer: bool = False) -> BenchResult:
    """Start a reproducer, stream ``rate`` poses/s for ``seconds``, measure (see the module doc).

    Parameters
    ----------
    task : {'dough', 'place'}
        The task and its model (:data:`TASKS`).
    load : int
        Busy processes to run beside it while the poses are sent (see :func:`busy_processes`).
    nice : int
        Niceness of the reproducer and of the measuring process (negative values need root
        or CAP_SYS_NICE).
    realtime : int
        SCHED_FIFO priority of both (the reproducer's ``realtime_priority``); 0: ordinary
        scheduling. The busy processes always run with ordinary scheduling at nice 0.
    moving : bool
        Run a movement meanwhile: a driver process publishes tool poses at 500 Hz and the
        reproducer's control loop commands it at 200 Hz (the tick shares the executor
        thread with the products).
    params : dict, optional
        More reproducer parameters.
    domain : int, optional
        ``ROS_DOMAIN_ID``; default: a free one from :func:`tp_gmm_nodes.launching.acquire_domain`.
    work : path, optional
        Folder for the model, logs and ROS logs (default: a new temporary folder).
    model_path : path, optional
        Model to serve, of ``task`` (default: one trained here on synthetic demonstrations).
    live_view : bool
        Run a ``live_view`` process beside it (its default niceness) and a Foxglove client
        process connected to it and subscribed to every channel (reading what arrives, as a
        remote browser's connection would; :func:`_start_live_view`).
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # as the node (launching)
    import rclpy

    from tp_gmm_core import load_model
    from tp_gmm_nodes.launching import ProcessGroup, acquire_domain, ros_environment

    moving = moving or steer             # steering needs a movement to re-plan
    handle = None
    if domain is None:
        domain, handle = acquire_domain()
    work = Path(work) if work is not None else Path(tempfile.mkdtemp(prefix='bench_reproducer_'))
    bench = TASKS[task]
    if model_path is None:
        model_path = work / 'model.npz'
        bench.train(model_path)
    params = {'model_path': str(model_path), 'realtime_priority': int(realtime), **bench.params,
              **({'duration': seconds + 30.0} if moving else {}), **(params or {})}
    context = rclpy.Context()
    try:
        env = ros_environment(domain, log_dir=work / 'ros_log')
        with ProcessGroup(env, work / 'logs') as group:
            proc = group.start('reproducer', _reproducer_command(params, nice))
            if moving:
                group.start('driver', [sys.executable, '-c', _DRIVER])
            if live_view:
                _start_live_view(group, bench)
            rclpy.init(context=context, domain_id=domain)
            topics = {f.topic for f in _frames_of(bench)}
            measured = _measure(_Probe(context, topics), proc, bench, rate, seconds, load=load,
                                realtime=realtime, moving=moving, steer=steer)
            alive, output = proc.running, proc.output()
            view = _stop_live_view(group) if live_view else ''
    finally:
        rclpy.try_shutdown(context=context)
        if handle is not None:
            handle.close()
    n, sent_for, last_stamp, rec, final, ticks, steered = measured
    model = load_model(model_path)
    final_error, final_is_last = _final_check(final, n, last_stamp, model, bench, params)
    return BenchResult(rate=rate, seconds=seconds, task=task, load=load, moving=moving,
                       n_poses=n,
                       sent_for=sent_for,
                       latency_ms=rec[:, 1] * 1e3, arrival=rec[:, 0], frames_seq=rec[:, 2],
                       final_error=final_error, final_is_last_pose=final_is_last, alive=alive,
                       output=output, costs=in_process_costs(model, bench, params),
                       tick_ms=ticks if moving else None, live_view=view,
                       steer_ms=steered[0], n_steer=steered[1])


def _start_live_view(group: Any, bench: BenchTask) -> None:
    """A ``live_view`` on a free port for the task's frames, and a client process connected to
    it and subscribed to every channel, reading without decoding (the decoding of a remote
    browser is not the robot's work); both run until :func:`_stop_live_view`."""
    from tp_gmm_nodes.launching import node_command
    from tp_gmm_nodes.live_scene import parse_serving_url
    frames = {k: v for k, v in bench.params.items() if k.startswith('frame_')}
    view = group.start('live_view', node_command('tp_gmm_nodes.live_view',
                                                  params={'port': 0, **frames}))
    if not view.wait_for_output('live view: serving on ', 60):
        raise RuntimeError('the live view did not start:\n' + view.output())
    url = parse_serving_url(view.output())
    client = group.start('client', [sys.executable, '-m', 'tp_gmm_nodes.foxglove_client', str(url),
                                    '--seconds', '0', '--no-decode'])
    deadline = time.monotonic() + 60
    while 'a client subscribed to' not in view.output() and time.monotonic() < deadline:
        if not client.running:
            raise RuntimeError('the Foxglove client stopped:\n' + client.output())
        time.sleep(0.1)


def _stop_live_view(group: Any) -> str:
    """Stop the client and the view; what the client received and the view dropped."""
    client, view = group.nodes['client'], group.nodes['live_view']
    client.stop()
    view.stop()
    received = next((line for line in client.output().splitlines()
                     if 'channels subscribed' in line), 'the client said nothing')
    dropped = next((line.split('stopped: ', 1)[1] for line in view.output().splitlines()
                    if 'stopped: inputs dropped' in line), 'the view said nothing at its stop')
    return f'a client connected and subscribed: {received}; the view: {dropped}'


def in_process_costs(model: Any, bench: BenchTask, params: dict[str, Any], *,
                     n_ticks: int = 200, n_replans: int = 50) -> InProcessCosts:
    """Time the executor thread's work for ``model`` served as the reproducer configured by
    ``params`` serves it (:class:`InProcessCosts`): a movement from a measured tool pose
    40 mm from the retrieved start, ticked at ``control_rate``."""
    from tp_gmm_nodes.reproduction import ReproducerConfig, TaskFrames
    config = ReproducerConfig.from_mapping(params, ignore_unknown=True)
    frames = TaskFrames(frames=config.frames)
    names = {f.topic: f.name for f in config.frames}
    for i in range(2):
        topic, position, quaternion = bench.pose(i)
        frames.update(position, quaternion, names[topic])
    product = []
    for i in range(n_ticks):
        A, b = bench.frames(i + 2)
        t0 = time.perf_counter()
        model.product(A, b, validate=False)
        product.append(time.perf_counter() - t0)
    ctl = _movement(model, config, frames)
    ticks = _timed_ticks(ctl, frames, n_ticks, lambda i: None)
    replans = _timed_ticks(ctl, frames, n_replans,
                           lambda i: _moved(frames, bench, names, i + 2, ctl.retrieval))
    taking = _movement(model, config, frames)
    frame_set = _timed_ticks(taking, frames, n_ticks, lambda i: None,
                             before=lambda i: _moved(frames, bench, names, i + 100,
                                                     taking.retrieval, message=True))
    return InProcessCosts(ctl.retrieval.description, _ms(product), _ms(ticks), _ms(replans),
                          1e3 * max(replans), _ms(frame_set), n_ticks, n_replans,
                          os.environ.get('OPENBLAS_NUM_THREADS', 'unset: one per core'))


def _ms(seconds: list[float]) -> float:
    return 1e3 * float(np.median(seconds))


def _movement(model: Any, config: Any, frames: Any) -> Any:
    """A movement of ``model`` as the start service makes one, from a tool pose 40 mm off."""
    from tp_gmm_nodes.reproduction import (
        MovementController,
        ToolOrientation,
        check_model,
        make_retriever,
        model_duration,
        plan_start,
    )
    duration = config.duration if config.duration > 0 else model_duration(model)
    served = check_model(model, config)
    retriever = make_retriever(model, config, duration=duration)
    tool = ToolOrientation.of(config, served)
    current = frames.current
    first = retriever.reference.path([0.0], current.A, current.b)
    start = first.positions[0] + np.array([0.04, 0.0, 0.0])
    orientation = None if first.orientations is None else first.orientations[0]
    plan = plan_start(retriever, current, start, config, duration, orientation=orientation,
                      tool=tool)
    ctl = MovementController(config, duration, 0.0, retriever, plan, tool)
    ctl.prepare(current)
    return ctl


def _moved(frames: Any, bench: BenchTask, names: dict[str, str], i: int, retriever: Any, *,
           message: bool = False) -> None:
    """The ``i``-th pose of ``bench`` taken as the node takes it: the frames, their products
    (and with ``message`` the products message)."""
    from tp_gmm_nodes.reproduction import frame_products
    from tp_gmm_runtime.messages import encode_products
    topic, position, quaternion = bench.pose(i)
    frames.update(position, quaternion, names[topic])
    current = frames.current
    mix = frame_products(retriever, current)
    if message and mix is not None:
        encode_products(mix.weights, mix.means, mix.covariances, frames_stamp=0.0,
                        frames_seq=current.seq, n_frames=len(current.A),
                        kind='pose' if retriever.pose else 'position')


def _timed_ticks(ctl: Any, frames: Any, n: int, between: Any, *, before: Any = None,
                 ) -> list[float]:
    """Seconds of each of ``n`` control ticks one period apart (``between(i)`` untimed before
    tick ``i``, ``before(i)`` timed with it)."""
    period = ctl.config.period
    names = [f.name for f in frames.pose_frames]
    costs = []
    for i in range(n):
        between(i)
        now = ctl.last_command_time + period
        t0 = time.perf_counter()
        if before is not None:
            before(i)
        tick = ctl.tick(now, frames=frames, last_tool_pose=now,
                        last_frame_poses=dict.fromkeys(names, now))
        costs.append(time.perf_counter() - t0)
        if tick.finished is not None:
            raise RuntimeError(f'the timed movement ended: {tick.finished}')
    return costs


_DRIVER = """
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException
from tp_gmm_runtime import qos
from tp_gmm_runtime.messages import arrays_to_pose
rclpy.init()
node = rclpy.create_node('bench_driver')
pub = node.create_publisher(PoseStamped, '/wam/tool_pose', qos.RELIABLE)
node.create_timer(0.002, lambda: pub.publish(arrays_to_pose(
    [0.4, 0.0, 0.4], [1.0, 0.0, 0.0, 0.0], 'wam_base', node.get_clock().now().to_msg())))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""
"""A driver's tool poses at 500 Hz (``--moving``): the reproducer's liveness and start."""


def _frames_of(bench: BenchTask) -> tuple[Any, ...]:
    """The frames read from topics of ``bench``'s reproducer configuration."""
    from tp_gmm_nodes.reproduction import ReproducerConfig
    return tuple(f for f in ReproducerConfig(**bench.params).frames if not f.fixed)


def _reproducer_command(params: dict[str, Any], nice: int) -> list[str]:
    from tp_gmm_nodes.launching import node_command
    command = node_command('tp_gmm_nodes.reproducer', params=params)
    if nice:
        os.setpriority(os.PRIO_PROCESS, 0, int(nice))       # the measuring side too
        return ['nice', '-n', str(int(nice)), *command]
    return command


def _measure(probe: _Probe, proc: Any, bench: BenchTask, rate: float, seconds: float, *,
             load: int, realtime: int, moving: bool, steer: bool = False,
             ) -> tuple[int, float, Any, np.ndarray, Any, np.ndarray, tuple[Any, int]]:
    """Warm up, start a movement if asked, stream the poses beside ``load`` busy processes;
    then the intervals (ms) between the reproducer's commands meanwhile, and with ``steer``
    the steering latencies (ms) of as many steering messages sent after them at ``rate``."""
    from tp_gmm_nodes.scheduling import set_realtime_priority
    from tp_gmm_runtime.messages import decode_products
    try:
        if realtime:      # the measuring side too: its delays would count as the reproducer's
            set_realtime_priority(realtime)
        _wait_ready(probe, proc, bench)
        if moving:
            _start_movement(probe, proc)
        with busy_processes(load):
            n, sent_for, last_stamp = _stream(probe, bench, rate, seconds)
            steered = _steer_stream(probe, bench, rate, seconds) if steer else (None, 0)
        if moving and not any(s == 'moving' for s in probe.status[-1:]):
            raise RuntimeError(f'the movement did not run through the measurement '
                               f'(status {probe.status[-1:]})')
        with probe.lock:
            rec = np.array(probe.records, dtype=float).reshape(-1, 3)
            final = decode_products(probe.last) if probe.last is not None else None
            ticks = np.diff(np.sort(np.array(probe.commands, dtype=np.int64))) / 1e6
    finally:
        probe.close()
    return n, sent_for, last_stamp, rec, final, ticks, steered


def _steer_stream(probe: _Probe, bench: BenchTask, rate: float,
                  seconds: float) -> tuple[np.ndarray, int]:
    """Send ``rate * seconds`` steering messages on time during the movement, each a new
    via-point (late in the movement, in the task's last frame) replacing every one before
    (``clear``); returns the latencies (ms) from each message to its answer, and how many
    were sent (the reproducer's reader keeps the newest: the others are not answered)."""
    import json

    from std_msgs.msg import String
    frame = _frames_of(bench)[-1].name
    n, period = int(rate * seconds), 1.0 / rate
    sent: dict[str, float] = {}
    with probe.lock:
        probe.answers.clear()
    start = time.monotonic()
    for i in range(n):
        name = f'v{i}'
        doc = {'clear': True, 'via_points': [{'name': name, 'frame': frame, 'phase': 0.95,
                                              'position': [0.0, 0.002 * (i % 5), 0.10]}]}
        sent[name] = time.monotonic()
        probe.steer_pub.publish(String(data=json.dumps(doc)))
        delay = start + (i + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    deadline = time.monotonic() + 5.0     # a message superseded in the reader's queue is lost
    while time.monotonic() < deadline and not any(f"'v{n - 1}'" in a for _, a in probe.answers):
        time.sleep(0.01)
    latencies = []
    with probe.lock:
        for arrival, answer in probe.answers:
            names = [k for k in sent if f"via-point '{k}'" in answer]
            if len(names) == 1 and answer.startswith('steering: '):
                latencies.append(1e3 * (arrival - sent.pop(names[0])))
    return np.array(latencies), n


def _start_movement(probe: _Probe, proc: Any) -> None:
    """Call /reproducer/start until the reproducer has heard the driver."""
    from std_srvs.srv import Trigger
    client = probe.node.create_client(Trigger, '/reproducer/start')
    deadline = time.monotonic() + 30
    if not client.wait_for_service(timeout_sec=30):
        raise RuntimeError('no /reproducer/start service:\n' + proc.output())
    while True:
        future = client.call_async(Trigger.Request())
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        answer = future.result()
        if answer is not None and answer.success:
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f'the movement did not start: {answer}\n{proc.output()}')
        time.sleep(0.2)


def _ordinary_scheduling() -> None:
    """In a child: the default policy and nice 0, whatever the benchmark itself runs with."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    os.setpriority(os.PRIO_PROCESS, 0, 0)


@contextlib.contextmanager
def busy_processes(n: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``n`` processes that each keep a core busy (a Python loop) until the block ends."""
    procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                              stdin=subprocess.DEVNULL, preexec_fn=_ordinary_scheduling)
             for _ in range(max(0, int(n)))]
    try:
        time.sleep(0.5 if procs else 0.0)         # let the scheduler see them as busy
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait()


def _wait_ready(probe: _Probe, proc: Any, bench: BenchTask) -> None:
    """Wait for the model, warm up the products path once (every frame given a pose)."""
    deadline = time.monotonic() + 30
    while not any('model loaded' in s for s in probe.status) and time.monotonic() < deadline:
        time.sleep(0.05)
    if not probe.status:
        raise RuntimeError('reproducer did not start:\n' + proc.output())
    stamp = None
    for i in range(len(probe.pubs)):                                   # warm-up
        topic, position, quaternion = bench.pose(i + 50)
        stamp = probe.publish(topic, position, quaternion)
    if stamp is not None:
        probe.wait_for_products(_seconds(stamp), WAIT_FOR_PRODUCTS)


def _stream(probe: _Probe, bench: BenchTask, rate: float,
            seconds: float) -> tuple[int, float, Any]:
    """Send ``rate * seconds`` poses on time (the measurement starts here).

    Returns the number of poses, the seconds it took and the last pose's stamp.
    """
    with probe.lock:
        probe.records.clear()
        probe.commands.clear()
    poses = [bench.pose(i) for i in range(600)]
    n = int(rate * seconds)
    period = 1.0 / rate
    start = time.monotonic()
    last_stamp = None
    for i in range(n):
        last_stamp = probe.publish(*poses[i % 600])
        delay = start + (i + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    end = time.monotonic()
    end_ns = time.time_ns()        # the clock of the DDS source timestamps
    if last_stamp is not None:   # the final check needs the last pose's products, if they come
        probe.wait_for_products(_seconds(last_stamp), WAIT_FOR_PRODUCTS)
    with probe.lock:    # the run's figures: products that came within RECORD_GRACE of its end
        probe.records[:] = [r for r in probe.records if r[0] <= end + RECORD_GRACE]
        probe.commands[:] = [c for c in probe.commands if c <= end_ns]
    return n, end - start, last_stamp


def _seconds(stamp: Any) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def _final_check(final: Any, n: int, last_stamp: Any, model: Any, bench: BenchTask,
                 params: dict[str, Any]) -> tuple[float | None, bool]:
    """Max distance of the last products' means to those the reproducer with ``params``
    serves for the last poses; are they those of the last pose."""
    from tp_gmm_nodes.reproduction import ReproducerConfig, make_retriever
    if final is None or n == 0:
        return None, False
    A, b = bench.frames(n)
    served = make_retriever(model, ReproducerConfig.from_mapping(params, ignore_unknown=True))
    error = float(np.abs(final.means - served.products(A, b).means).max())
    return error, abs(final.frames_stamp - _seconds(last_stamp)) < 1e-6


def parse_params(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` items as reproducer parameters, each value read as YAML, as ROS reads
    ``-p NAME:=VALUE`` (``0.5`` a double, ``20`` an integer, ``[a, b]`` a list)."""
    import yaml
    params = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ValueError(f'--param {item!r}: give NAME=VALUE, e.g. visualisation_rate=0.5')
        params[name] = yaml.safe_load(text)
    return params


def _with_node_environment(argv: list[str]) -> None:
    """Run this command again with the nodes' environment (:data:`NODE_ENVIRONMENT`) where it
    is not set: the in-process costs are those of the node's work, and BLAS reads its thread
    count when it loads."""
    missing = {k: v for k, v in NODE_ENVIRONMENT.items() if k not in os.environ}
    if missing:
        os.execve(sys.executable, [sys.executable, os.path.abspath(__file__), *argv],
                  {**os.environ, **missing})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--task', choices=sorted(TASKS), default='dough',
                        help='dough: TP-GMM of the dough task (default); place: PoseTPGMM of '
                             'the three-frame approach-and-place task')
    parser.add_argument('--rate', type=float, default=100.0,
                        help='frame poses per second (default 100)')
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='length of the run (default 10)')
    parser.add_argument('--load', type=int, default=0, metavar='N',
                        help='busy processes running beside the reproducer (default 0)')
    parser.add_argument('--nice', type=int, default=0,
                        help='niceness of the reproducer and of this measuring process '
                             '(negative: needs root; default 0)')
    parser.add_argument('--realtime', type=int, default=0, metavar='PRIORITY',
                        help='SCHED_FIFO priority of both (the reproducer\'s realtime_priority; '
                             'default 0: ordinary scheduling)')
    parser.add_argument('--steer', action='store_true',
                        help='after the poses, as many steering messages (a new via-point '
                             'each) during a movement: via-point to re-planned movement latency')
    parser.add_argument('--moving', action='store_true',
                        help='run a movement meanwhile (a driver process, the control loop)')
    parser.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                        help='a reproducer parameter (repeatable)')
    parser.add_argument('--domain', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one, file-locked)')
    parser.add_argument('--live-view', type=int, default=0, metavar='PAIRS',
                        help='PAIRS runs without, then with a live_view and a Foxglove client '
                             'connected and subscribed to every channel, alternating (default 0: '
                             'one run without)')
    args = parser.parse_args(argv)
    _with_node_environment(sys.argv[1:] if argv is None else argv)
    plan = [False, True] * args.live_view or [False]
    try:
        params = parse_params(args.param)
        for with_view in plan:
            result = run(args.rate, args.seconds, task=args.task, load=args.load,
                         nice=args.nice, realtime=args.realtime, moving=args.moving,
                         steer=args.steer,
                         params=params, domain=args.domain, live_view=with_view)
            if args.live_view:
                print('WITH a live view and a connected client' if with_view
                      else 'WITHOUT a live view')
            print('\n'.join(result.lines()), flush=True)
    except (RuntimeError, OSError, ValueError) as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
