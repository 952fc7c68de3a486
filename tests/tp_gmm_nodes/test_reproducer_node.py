"""The reproducer as a real process over DDS: products, commands, driver loss, bad frames."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_core.tasks import Dough, task_frames
from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import arrays_to_pose, decode_impedance, decode_products

from fault_helpers import served_products, small_model
from ros_helpers import LATCHED, RosClient, collect_sent, quiet, start_reproducer, wait_for

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('model') / 'model.npz'
    return path, small_model(path, seed=3, n_components=6, duration=8.0)


def _dough_pose(x, y, yaw, z=0.02, stamp=None):
    return arrays_to_pose([x, y, z], rotation_to_quaternion(yaw_rotation(yaw)), 'wam_base', stamp)


class FakeDriverPoses:
    """Publishes /wam/tool_pose at 100 Hz from the test, until paused (a driver going silent)."""

    def __init__(self, client):
        self.pub = client.publisher('/wam/tool_pose', PoseStamped)
        self.running = True
        self.alive = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while self.running:
            if self.alive:
                self.pub.publish(arrays_to_pose([0.4, 0, 0.4], [1, 0, 0, 0], 'wam_base'))
            time.sleep(0.01)

    def stop(self):
        self.running = False
        self.thread.join(1.0)


def test_products_commands_driver_loss_and_bad_frames(processes, ros_context, model_file):
    path, model = model_file
    proc = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer', params={
        'model_path': str(path), 'control_rate': 100.0, 'duration': 3.0, 'driver_timeout': 0.3}))
    client = RosClient(ros_context)
    products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
    commands = collect_sent(client, '/wam/impedance_command', Float64MultiArray)
    modes = client.collect('/wam/mode', String)
    status = collect_sent(client, '/reproducer/status', String, LATCHED)
    dough_pub = client.publisher('/dough/pose', PoseStamped)
    driver = FakeDriverPoses(client)
    try:
        assert wait_for(lambda: 'model loaded' in status.last.data, 120), proc.output()
        # Start without a dough frame: refused with a reason.
        res = client.call(Trigger, '/reproducer/start')
        assert not res.success and 'no valid dough frame' in res.message

        dough = Dough(0.8, 0.3, 1.2)
        assert wait_for(lambda: (dough_pub.publish(_dough_pose(dough.x, dough.y, dough.yaw)),
                                 len(products) > 0)[1], 60)
        got = decode_products(products.last)
        A, b = task_frames(dough, 1)
        ref = served_products(model, A[0], b[0])
        np.testing.assert_allclose(got.means, ref.means, atol=1e-9)
        np.testing.assert_allclose(got.covariances, ref.covariances, atol=1e-12)
        first_seq = got.frames_seq

        # A NaN pose and a non-unit quaternion are rejected: no new products, the node stays up.
        bad = _dough_pose(np.nan, 0.0, 0.0)
        dough_pub.publish(bad)
        bad = _dough_pose(0.7, 0.0, 0.0)
        bad.pose.orientation.w = 3.0
        dough_pub.publish(bad)
        assert proc.wait_for_output('rejected dough pose', 60)
        time.sleep(0.3)
        assert decode_products(products.last).frames_seq == first_seq and proc.running

        res = start_reproducer(client)
        assert res.success, res.message
        # It plans from where the (fake) driver says the tool is (the default retrieval,
        # 'lqt', tracks the published products), and says how far that was.
        reference = model.retriever().reference            # what 'lqt' tracks: product-gmr
        retrieved = reference.path([0.0], A[0], b[0]).positions
        away = np.linalg.norm(retrieved[0] - [0.4, 0.0, 0.4])
        from tp_gmm_nodes.reproduction import PLAN_SPEED_FRACTION
        planned = PLAN_SPEED_FRACTION * 0.5          # within max_attractor_speed (0.5 m/s)
        assert (f'retrieval lqt (double integrator tracking product-gmr, speed <= {planned:g} '
                'm/s)' in res.message), res.message
        assert f'robot {away:.3f} m and ' in res.message
        assert ('deg from the retrieved start, planned from there (the orientation blended out '
                'over 1.50 s)') in res.message
        assert wait_for(lambda: len(commands) > 30, 60)
        assert modes.messages[0].data == 'impedance'
        cmds = [decode_impedance(m) for m in list(commands.messages)]
        np.testing.assert_allclose(cmds[0].position, [0.4, 0.0, 0.4], atol=1e-9)   # exactly
        assert abs(cmds[0].quaternion @ [1.0, 0.0, 0.0, 0.0]) > 1 - 1e-9   # and as it is turned
        for c in cmds:
            assert np.all(np.isfinite(c.position)) and np.all(np.isfinite(c.stiffness))
            eig = np.linalg.eigvalsh(c.stiffness)
            assert eig.min() >= 300 - 1e-6 and eig.max() <= 2000 + 1e-6

        # The driver goes silent: commands stop, the movement pauses, and resumes afterwards.
        # (Counted: a test thread stalled on a loaded host may have paused it before.)
        silent, back = (proc.output().count(t) for t in ('robot driver silent',
                                                          'robot driver is back'))
        driver.alive = False
        assert wait_for(lambda: proc.output().count('robot driver silent') > silent, 60)
        assert wait_for(lambda: status.last.data == 'paused: robot driver silent', 60)
        paused = status.sent[-1]
        time.sleep(1.0)      # the driver stays silent; so must the reproducer
        resumed = time.time()
        n_silent = len(commands)
        late = [t for t in list(commands.sent) if paused < t < resumed]    # by when they were sent
        assert not late, f'{len(late)} commands sent to a silent driver'
        driver.alive = True
        assert wait_for(lambda: proc.output().count('robot driver is back') > back, 60)
        assert wait_for(lambda: len(commands) > n_silent + 10, 60)

        # Moving the dough during the movement: new products at once, the attractor follows.
        moved = Dough(0.6, -0.2, -0.8)
        dough_pub.publish(_dough_pose(moved.x, moved.y, moved.yaw))
        assert wait_for(lambda: decode_products(products.last).frames_seq > first_seq, 60)
        A2, b2 = task_frames(moved, 1)
        np.testing.assert_allclose(
            decode_products(products.last).means, served_products(model, A2[0], b2[0]).means,
            atol=1e-9
        )

        assert wait_for(lambda: status.last.data == 'done', 60), status.last.data
        assert wait_for(lambda: modes.last.data == 'hold', 60)
        assert wait_for(lambda: quiet(commands, 1.0), 60)   # the last command has landed
        final = decode_impedance(commands.last)
        expected = reference.path([3.0], A2[0], b2[0]).positions
        assert np.linalg.norm(final.position - expected[0]) < 0.05
        assert 'fastest attractor step' in proc.output() and '(clipped)' not in proc.output()
        assert proc.running
    finally:
        driver.stop()
        client.close()
    assert processes.stop('reproducer') == 0, proc.output()


def test_model_from_the_topic_and_rejected_models(processes, ros_context, model_file, tmp_path):
    path, model = model_file
    broken = tmp_path / 'broken.npz'
    broken.write_bytes(path.read_bytes()[:200])
    proc = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer',
                                                      params={'model_path': str(broken)}))
    client = RosClient(ros_context)
    try:
        status = client.collect('/reproducer/status', String, LATCHED)
        assert proc.wait_for_output('rejected model_path', 120), proc.output()
        model_pub = client.publisher('/tp_gmm/model', UInt8MultiArray, LATCHED)
        model_pub.publish(UInt8MultiArray(data=b'not a model at all'))
        assert proc.wait_for_output('rejected the model from /tp_gmm/model', 60)
        model_pub.publish(UInt8MultiArray(data=path.read_bytes()))
        assert wait_for(lambda: status.last is not None
                        and status.last.data == 'idle: model loaded', 60), proc.output()
        assert proc.running
    finally:
        client.close()


def _reproducer_fed_by_hand(processes, ros_context, params, env=None):
    """A reproducer with its model loaded, a client, and a dough-pose publisher it hears."""
    proc = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer', params=params),
                           env=env)
    client = RosClient(ros_context)
    status = client.collect('/reproducer/status', String, LATCHED)
    dough_pub = client.publisher('/dough/pose', PoseStamped)
    try:
        assert wait_for(lambda: status.last is not None and 'model loaded' in status.last.data,
                        30), proc.output()
        assert wait_for(lambda: dough_pub.get_subscription_count() > 0, 10)
    except BaseException:
        client.close()
        raise
    return proc, client, dough_pub


def test_products_never_wait_for_a_slow_visualisation(processes, ros_context, model_file):
    """Every dough pose is answered while each visualisation update takes a second.

    The test-only hook makes every marker/path update sleep 1 s. With the visualisation on
    the executor thread (before), the poses that arrived meanwhile were superseded
    (keep-last-1) and never got products; in its own thread it delays nothing.
    """
    from visualization_msgs.msg import MarkerArray

    from tp_gmm_nodes.reproducer import TEST_VISUALISATION_DELAY
    path, model = model_file
    proc, client, dough_pub = _reproducer_fed_by_hand(
        processes, ros_context, {'model_path': str(path)}, env={TEST_VISUALISATION_DELAY: '1.0'})
    products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
    markers = client.collect('/tp_gmm/markers', MarkerArray, LATCHED)
    try:
        n = 12
        for i in range(n):                 # 0.1 s apart: far more than a products computation
            dough_pub.publish(_dough_pose(0.6 + 0.01 * i, 0.0, 0.05 * i))
            time.sleep(0.1)
        assert wait_for(lambda: len(products) >= n, 10), len(products)
        seqs = [decode_products(m).frames_seq for m in list(products.messages)]
        assert seqs == list(range(1, n + 1))            # every pose, in order
        A, b = task_frames(Dough(0.6 + 0.01 * (n - 1), 0.0, 0.05 * (n - 1)), 1)
        np.testing.assert_allclose(decode_products(products.last).means,
                                   served_products(model, A[0], b[0]).means, atol=1e-9)
        assert wait_for(lambda: len(markers) > 0, 10)   # the visualisation did run
        assert proc.running
    finally:
        client.close()
    assert processes.stop('reproducer') == 0, proc.output()


def test_the_planned_path_shows_the_last_frames_once_they_stop_moving(processes, ros_context,
                                                                        model_file):
    """The visualisation starts its updates right after a products publication when frames
    move; when they stop, the path of the last frames still comes (one period later).

    At 1 Hz the first update comes with the first pose and the stream (0.6 s) ends during
    the period after it: the update that shows the last frames is the one made when no
    further products come."""
    from nav_msgs.msg import Path as PathMsg

    from tp_gmm_core import load_model
    from tp_gmm_nodes.reproduction import (
        ReproducerConfig,
        TaskFrames,
        make_retriever,
        model_duration,
    )
    path, model = model_file
    proc, client, dough_pub = _reproducer_fed_by_hand(
        processes, ros_context, {'model_path': str(path), 'visualisation_rate': 1.0})
    paths = client.collect('/tp_gmm/path', PathMsg, LATCHED)
    try:
        n = 60
        for i in range(n):                 # 100 Hz for 0.6 s, then still
            dough_pub.publish(_dough_pose(0.55 + 0.004 * i, 0.0, 0.02 * i))
            time.sleep(0.01)
        config = ReproducerConfig()
        frames = TaskFrames()
        frames.update([0.55 + 0.004 * (n - 1), 0.0, 0.02],
                      rotation_to_quaternion(yaw_rotation(0.02 * (n - 1))))
        t = np.linspace(0.0, model_duration(load_model(path)), config.path_steps)
        # Idle, it shows the retrieval its plans track (a plan needs the robot's start).
        want = make_retriever(model, config).reference.path(t, frames.A, frames.b).positions

        def shown():
            msg = paths.last
            got = None if msg is None else np.array([[p.pose.position.x, p.pose.position.y,
                                                      p.pose.position.z] for p in msg.poses])
            return got is not None and got.shape == want.shape and np.allclose(got, want,
                                                                                atol=1e-9)
        assert wait_for(shown, 10), 'the last path is not that of the last frames'
        assert proc.running
    finally:
        client.close()
    assert processes.stop('reproducer') == 0, proc.output()
