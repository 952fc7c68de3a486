"""The wam_sim bridge as a real process over DDS: topics and rates, gravity compensation,
spring-damper, bad commands, teaching, the dough, fast mode and clean shutdown."""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from tp_gmm_core.frames import quaternion_to_rotation as quaternion_to_matrix
from tp_gmm_core.frames import rotation_to_quaternion as matrix_to_quaternion
from tp_gmm_core.tasks import PIN_RADIUS, Dough
from tp_gmm_nodes.launching import node_command
from wam_sim_bridge.command import (
    IMPEDANCE_LABEL,
    IMPEDANCE_V2_LABEL,
    pack_impedance_command,
    pack_impedance_command_v2,
)
from wam_sim_bridge.kinematics import pin_down_rotation, tool_yaw
from wam_sim_bridge.scene import DOUGH_COLOR, CameraModel
from wam_sim_bridge.wam_model import HOME_JOINTS, JOINT_NAMES

from ros_helpers import (
    BEST_EFFORT,
    LATCHED,
    RELIABLE,
    Repeater,
    RosClient,
    sim_time,
    wait_for,
    wait_sim_time,
)

pytestmark = [pytest.mark.ros, pytest.mark.sim]


def start_bridge(processes, **params):
    proc = processes.start('wam_sim', node_command('wam_sim_bridge.wam_sim', params=params))
    assert proc.wait_for_output('wam_sim ready', timeout=120.0), proc.output()
    return proc


def bridge_with_tool_and_mode(processes, client, **params):
    """The bridge started, its tool poses and mode collected, the first poses in."""
    proc = start_bridge(processes, **params)
    tool = client.collect('/wam/tool_pose', PoseStamped, RELIABLE)
    mode = client.collect('/wam/mode_state', String, LATCHED)
    assert wait_for(lambda: len(tool) > 10, 60.0)
    return proc, tool, mode


def stop_cleanly(proc, sig=signal.SIGINT):
    proc.signal(sig)
    try:
        code = proc.popen.wait(60.0)
    except Exception:
        code = None
    assert code == 0, f'exit code {code}\n{proc.output()[-3000:]}'
    assert 'stopped after' in proc.output()


def rate(box, window=None):
    """Messages per second of wall clock over their arrival times (printed, never asserted:
    it depends on the machine's load), optionally only those arrived within ``window``."""
    with box.lock:
        times = np.array(box.times)
    if window is not None:
        times = times[(times >= window[0]) & (times <= window[1])]
    if len(times) < 2:
        return 0.0
    return (len(times) - 1) / (times[-1] - times[0])


def stamps(box):
    with box.lock:
        return np.array([sim_time(m) for m in box.messages])


def stamp_rate(box, since=None):
    """Messages per second of simulated time, from the median step between header stamps
    (optionally from ``since`` on): the rate the simulator publishes at, whatever the load of
    the machine, even if a lagging subscriber here lost some (a reliable publisher keeps only
    its history's depth for a reader that does not keep up)."""
    t = stamps(box)
    t = t if since is None else t[t >= since]
    return 1.0 / float(np.median(np.diff(t))) if len(t) > 2 else 0.0


def xyz(pose_msg):
    p = pose_msg.pose.position
    return np.array([p.x, p.y, p.z])


def impedance_msg(position, yaw=0.0, K=None, velocity=(0, 0, 0), data=None):
    msg = Float64MultiArray()
    if data is None:
        data = pack_impedance_command(position, matrix_to_quaternion(pin_down_rotation(yaw)),
                                      np.diag([600.0, 800.0, 500.0]) if K is None else K, velocity)
    label, size = (IMPEDANCE_V2_LABEL, 33) if len(data) == 33 else (IMPEDANCE_LABEL, 19)
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)]
    msg.data = [float(v) for v in data]
    return msg


class Commander(Repeater):
    """Publishes one impedance command at 50 Hz from a thread (replaceable while running)."""

    def __init__(self, client, msg):
        self.msg = msg
        super().__init__(client.publisher('/wam/impedance_command', Float64MultiArray),
                         lambda: self.msg, 0.02)


@pytest.fixture
def client(ros_context):
    c = RosClient(ros_context, 'wam_sim_test')
    yield c
    c.close()


def set_mode(client, mode, mode_state):
    pub = client.publisher('/wam/mode', String)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 60.0)
    pub.publish(String(data=mode))
    assert wait_for(lambda: mode_state.last.data == mode, 60.0), \
        f'mode_state stayed {mode_state.last}'


def test_driver_topics_rates_and_camera(processes, client):
    proc = start_bridge(processes)
    joints = client.collect('/wam/joint_states', JointState, RELIABLE)
    tool = client.collect('/wam/tool_pose', PoseStamped, RELIABLE)
    images = client.collect('/camera/image_raw', Image, BEST_EFFORT)
    infos = client.collect('/camera/camera_info', CameraInfo, BEST_EFFORT)
    cam_pose = client.collect('/camera/pose', PoseStamped, LATCHED)
    mode = client.collect('/wam/mode_state', String, LATCHED)
    dough = client.collect('/dough/ground_truth', PoseStamped, RELIABLE)
    size = client.collect('/dough/ground_truth_size', Vector3Stamped, LATCHED)
    clock = client.collect('/clock', Clock, BEST_EFFORT)
    assert wait_for(lambda: len(joints) > 10 and len(images) > 2 and len(clock) > 10, 60.0)
    t0 = time.monotonic()
    since = wait_sim_time(joints, 3.0)                 # 3 s of simulated time
    window = (t0, time.monotonic())
    boxes = (('joint_states', joints), ('tool_pose', tool), ('image_raw', images),
             ('camera_info', infos), ('ground_truth', dough))
    print('arrival rates [Hz]: ' + ', '.join(f'{k} {rate(b, window):.1f}' for k, b in boxes))
    # Rates in simulated time (stamps): what the driver publishes, whatever the load.
    rates = {name: stamp_rate(box, since) for name, box in boxes}
    print('rates in simulated time [Hz]: ' + ', '.join(f'{k} {v:.1f}' for k, v in rates.items()))
    for name in ('joint_states', 'tool_pose'):
        assert rates[name] == pytest.approx(500, rel=0.01), (name, rates[name])
    for name in ('image_raw', 'camera_info', 'ground_truth'):
        assert rates[name] == pytest.approx(15, rel=0.05), (name, rates[name])
    counts = {name: int(np.sum(stamps(box) >= since)) for name, box in boxes}
    print(f'received in the 3 s: {counts}')

    js = joints.last
    assert list(js.name) == list(JOINT_NAMES) and js.header.frame_id == 'wam_base'
    assert len(js.position) == len(js.velocity) == len(js.effort) == 7
    assert np.array(js.position) == pytest.approx(HOME_JOINTS, abs=2e-3)
    assert tool.last.header.frame_id == 'wam_base'
    assert xyz(tool.last) == pytest.approx([0.40, 0.0, 0.40], abs=0.005)
    assert mode.last.data == 'hold'

    cam = CameraModel()
    info = infos.last
    assert (info.width, info.height, info.distortion_model) == (640, 480, 'plumb_bob')
    assert np.array(info.k).reshape(3, 3) == pytest.approx(cam.intrinsics)
    assert list(info.d) == [0.0] * 5 and info.header.frame_id == 'camera_optical'
    info_stamps = set(stamps(infos))
    img = next(m for m in reversed(list(images.messages)) if sim_time(m) in info_stamps)
    assert (img.width, img.height, img.encoding, img.step) == (640, 480, 'rgb8', 1920)

    assert wait_for(lambda: cam_pose.last is not None and size.last is not None, 60.0)
    pose = cam_pose.last
    assert pose.header.frame_id == 'wam_base'
    assert xyz(pose) == pytest.approx(cam.position)
    o = pose.pose.orientation
    R = quaternion_to_matrix([o.x, o.y, o.z, o.w])
    assert R[:, 2] == pytest.approx([0, 0, -1], abs=1e-9)  # optical z looks down
    assert xyz(dough.last) == pytest.approx([0.60, 0.0, 0.02])
    v = size.last.vector
    assert (v.x, v.y, v.z) == pytest.approx((0.20, 0.30, 0.02))

    # the published pose and intrinsics are the ones the image was rendered with
    pixels = np.frombuffer(bytes(img.data), np.uint8).reshape(480, 640, 3)
    K = np.array(info.k).reshape(3, 3)
    cam_pt = R.T @ (np.array([0.60, 0.0, 0.02]) - xyz(pose))
    u, w_, s = K @ cam_pt
    assert np.abs(pixels[int(round(w_ / s)),
                         int(round(u / s))].astype(int) - DOUGH_COLOR).max() <= 3

    ticks = [m.clock.sec + 1e-9 * m.clock.nanosec for m in list(clock.messages)[-200:]]
    assert np.all(np.diff(ticks) > 0)
    assert proc.running
    stop_cleanly(proc)


def test_gravity_compensation_holds_still_over_ros(processes, client):
    proc, tool, mode = bridge_with_tool_and_mode(processes, client, camera_enabled=False)
    set_mode(client, 'teach', mode)
    # 2 s of simulated time from 0.3 s after the switch (stamps: the client may lag behind).
    start = wait_sim_time(tool, 0.3) + 0.3
    wait_sim_time(tool, 2.0, since=start)
    with tool.lock:
        pos = np.array([xyz(m) for m in tool.messages if start <= sim_time(m) <= start + 2.0])
    drift = np.linalg.norm(pos - pos[0], axis=1).max()
    print(f'gravity compensation over ROS: {len(pos)} tool poses in 2 s, '
          f'drift {drift * 1e3:.4f} mm')
    assert len(pos) > 100
    assert drift < 0.001
    stop_cleanly(proc)


def test_spring_damper_reaches_the_attractor_then_reset(processes, client):
    proc, tool, mode = bridge_with_tool_and_mode(processes, client, camera_enabled=False)
    joints = client.collect('/wam/joint_states', JointState, RELIABLE)
    goal = np.array([0.55, 0.10, 0.20])
    cmd = Commander(client, impedance_msg(goal, yaw=0.3))
    try:
        set_mode(client, 'impedance', mode)
        reached = wait_for(lambda: np.linalg.norm(xyz(tool.last) - goal) < 0.005, 60.0)
        wait_sim_time(tool, 0.5)
        err = np.linalg.norm(xyz(tool.last) - goal)
        print(f'attractor error over ROS: {err * 1e3:.2f} mm')
        assert reached and err < 0.005
        o = tool.last.pose.orientation
        R = quaternion_to_matrix([o.x, o.y, o.z, o.w])
        assert R[:, 2] == pytest.approx([0, 0, -1], abs=0.03)
        assert np.sin(tool_yaw(R) - 0.3) == pytest.approx(0.0, abs=0.03)
    finally:
        cmd.stop()
    # commands stop: it holds where it is
    assert proc.wait_for_output('no impedance command for 0.2 s', 60.0), proc.output()
    since = wait_sim_time(tool, 0.3)        # poses of the hold, whatever the client's lag
    wait_sim_time(tool, 1.0, since=since)
    with tool.lock:
        held = np.array([xyz(m) for m in tool.messages if sim_time(m) >= since])
    assert np.linalg.norm(held - held[0], axis=1).max() < 0.002
    res = client.call(Trigger, '/wam_sim/reset')
    assert res.success
    assert wait_for(lambda: mode.last.data == 'hold', 60.0)
    assert wait_for(lambda: np.allclose(joints.last.position, HOME_JOINTS, atol=3e-3), 60.0), \
        joints.last.position
    assert client.call(Trigger, '/wam_sim/hold').success
    stop_cleanly(proc)


def test_bad_commands_are_rejected_and_the_process_stays_up(processes, client):
    proc, tool, mode = bridge_with_tool_and_mode(processes, client, camera_enabled=False)
    status = client.collect('/wam/command_status', String, LATCHED)
    good = np.array([0.50, 0.0, 0.30])
    cmd = Commander(client, impedance_msg(good))
    try:
        set_mode(client, 'impedance', mode)
        assert wait_for(lambda: np.linalg.norm(xyz(tool.last) - good) < 0.005, 60.0)
        assert wait_for(lambda: status.last is not None
                        and status.last.data == f'accepted: {IMPEDANCE_LABEL}', 60.0)
        far = [0.65, 0.25, 0.10]
        good_data = pack_impedance_command(far, matrix_to_quaternion(pin_down_rotation(0.0)),
                                           500 * np.eye(3))
        nan = good_data.copy()
        nan[8] = np.nan
        asym = good_data.copy()
        asym[8] = 300.0  # K[0, 1] != K[1, 0]
        nonpd = pack_impedance_command(far, [1, 0, 0, 0], np.diag([500.0, -50.0, 500.0]))
        outside = pack_impedance_command([1.4, 0.0, 0.2], [1, 0, 0, 0], 500 * np.eye(3))
        stiff = pack_impedance_command(far, [1, 0, 0, 0], np.diag([500.0, 500.0, 3000.0]))
        q_far = matrix_to_quaternion(pin_down_rotation(0.0))

        def v2(kr=(10.0, 20.0, 30.0), ratio=1.0, w=(0.0, 0.0, 0.0)):
            return pack_impedance_command_v2(far, q_far, 500 * np.eye(3), np.diag(kr), None, w,
                                             ratio)
        nan_kr = v2()
        nan_kr[20] = np.nan
        cases = [(nan, 'non-finite'), (asym, 'not symmetric'), (nonpd, 'not positive definite'),
                 (outside, 'outside the workspace'), (good_data[:12], 'needs 19 values'),
                 (stiff, 'refused, not clipped'), (nan_kr, 'non-finite values (NaN/inf) at '
                                                            'indices [20]'),
                 (v2(kr=(10.0, 20.0, 500.0)), 'K_r eigenvalues'),
                 (v2(kr=(10.0, -20.0, 30.0)), 'K_r is not positive definite'),
                 (v2(ratio=0.0), 'damping ratio'), (v2(w=(0.0, 9.0, 0.0)), 'angular velocity')]
        for data, reason in cases:
            x_before = xyz(tool.last)
            cmd.msg = impedance_msg(None, data=data)
            assert wait_for(lambda: reason in proc.output(), 60.0), f'no log of {reason!r}'
            assert wait_for(lambda: status.last.data.startswith('rejected: ')
                            and reason in status.last.data, 60.0), status.last.data
            wait_sim_time(tool, 0.4)
            moved = np.linalg.norm(xyz(tool.last) - x_before)
            assert moved < 0.01, (reason, moved)
            assert proc.running
        assert np.linalg.norm(xyz(tool.last) - good) < 0.015
        # a valid command is followed again
        cmd.msg = impedance_msg(far)
        assert wait_for(lambda: np.linalg.norm(xyz(tool.last) - far) < 0.005, 60.0)
        assert wait_for(lambda: status.last.data == f'accepted: {IMPEDANCE_LABEL}', 60.0)
    finally:
        cmd.stop()
    out = proc.output()
    assert out.count('impedance command rejected') >= len(cases)
    assert 'Traceback' not in out
    stop_cleanly(proc)


def test_teach_service_records_a_rolling_motion(processes, client):
    dough = Dough(0.62, 0.05, 0.4)
    proc, tool, mode = bridge_with_tool_and_mode(
        processes, client, camera_enabled=False, teach_duration=5.0, teach_seed=7,
        dough_x=dough.x, dough_y=dough.y, dough_yaw=dough.yaw)
    joints = client.collect('/wam/joint_states', JointState, RELIABLE)
    modes_seen = []
    client.node.create_subscription(String, '/wam/mode_state', lambda m: modes_seen.append(m.data),
                                    LATCHED)
    n0 = len(joints)
    t0 = time.monotonic()
    res = client.call(Trigger, '/wam_sim/teach', timeout=120.0)
    t1 = time.monotonic()
    assert res.success, res.message
    assert 'path length' in res.message
    # The robot holds where the teacher left it: wait until the client has every pose of the
    # demonstration (it may lag behind on a loaded host), i.e. 0.5 s of simulated hold.
    assert wait_for(lambda: modes_seen[-1:] == ['hold'], 60.0), modes_seen

    def holding():
        with tool.lock:
            last = np.array([xyz(m) for m in tool.messages[-250:]])
        away = np.linalg.norm(last[-1] - [0.4, 0.0, 0.4]) > 0.05      # not home, where it began
        return away and np.ptp(last, axis=0).max() < 1e-3

    assert wait_for(holding, 60.0)
    print(f'teach service answered after {t1 - t0:.2f} s: {res.message}; '
          f'joint states arrived during the call at {rate(joints, (t0, t1)):.0f} Hz')
    assert t1 - t0 > 4.0                        # real time: the demonstration takes its 5 s
    # The simulation kept running meanwhile: every step's joint state, in simulated time.
    during = stamps(joints)[n0:]
    assert np.ptp(during) > 5.0 and np.median(np.diff(during)) == pytest.approx(0.002, abs=1e-6)
    with tool.lock:
        recorded = [xyz(m) for m, t in zip(tool.messages, tool.times) if t >= t0]
    pos = np.array(recorded)
    on = dough.contains_xy(pos) & (np.abs(pos[:, 2] - (dough.thickness + PIN_RADIUS)) < 0.01)
    local = dough.to_local(pos[on])
    print(f'recorded {len(pos)} poses, {on.sum()} rolling on the dough, stroke '
          f'{np.ptp(local[:, 0]) * 1e3:.0f} mm along the minor axis, '
          f'{np.ptp(local[:, 1]) * 1e3:.0f} mm along the major')
    assert on.sum() > 0.3 * 5.0 * 500          # 30 % of the 5 s demonstration on the dough
    assert np.ptp(local[:, 0]) > 0.6 * dough.minor
    assert np.ptp(local[:, 1]) < 0.04
    assert 'teach' in modes_seen and mode.last.data == 'hold'
    stop_cleanly(proc)


def _param(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=value))


def test_dough_command_and_parameters_move_the_dough(processes, client):
    proc = start_bridge(processes, camera_rate=15.0)
    dough = client.collect('/dough/ground_truth', PoseStamped, RELIABLE)
    size = client.collect('/dough/ground_truth_size', Vector3Stamped, LATCHED)
    images = client.collect('/camera/image_raw', Image, BEST_EFFORT)
    assert wait_for(lambda: len(dough) > 2 and size.last is not None, 60.0)
    pub = client.publisher('/wam_sim/dough_command', PoseStamped)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 60.0)
    msg = PoseStamped()
    msg.header.frame_id = 'wam_base'
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 0.70, -0.20, 0.5  # z ignored
    yaw = 2.0  # folded into (-pi/2, pi/2]: 2.0 - pi
    msg.pose.orientation.z, msg.pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
    pub.publish(msg)

    def moved():
        m = dough.last
        return m is not None and abs(m.pose.position.x - 0.70) < 1e-9

    assert wait_for(moved, 60.0)
    m = dough.last
    assert xyz(m) == pytest.approx([0.70, -0.20, 0.02])
    got_yaw = 2 * np.arctan2(m.pose.orientation.z, m.pose.orientation.w)
    assert got_yaw == pytest.approx(yaw - np.pi)
    # the camera sees it there (an image rendered after the move)
    assert wait_for(lambda: sim_time(images.last) > sim_time(m), 60.0)
    img = images.last
    pixels = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width, 3)
    u, v = np.round(CameraModel().project([[0.70, -0.20, 0.02]])[0]).astype(int)
    assert np.abs(pixels[v, u].astype(int) - DOUGH_COLOR).max() <= 3
    # a frame other than wam_base is refused
    msg.header.frame_id = 'camera_optical'
    pub.publish(msg)
    assert wait_for(lambda: 'dough_command ignored' in proc.output(), 60.0)

    res = client.call(SetParameters, '/wam_sim/set_parameters',
                      SetParameters.Request(parameters=[_param('dough_minor', 0.16),
                                                        _param('dough_x', 0.5)]))
    assert all(r.successful for r in res.results)
    assert wait_for(lambda: size.last.vector.x == pytest.approx(0.16), 60.0)
    assert wait_for(lambda: abs(dough.last.pose.position.x - 0.5) < 1e-9, 60.0)
    res = client.call(SetParameters, '/wam_sim/set_parameters',
                      SetParameters.Request(parameters=[_param('dough_minor',
                                                               0.5)]))  # minor > major
    assert not res.results[0].successful and 'minor' in res.results[0].reason
    # The camera can be switched off and on at run time; start-up-only parameters are refused.
    res = client.call(SetParameters, '/wam_sim/set_parameters', SetParameters.Request(parameters=[
        Parameter(name='camera_enabled', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                              bool_value=False))]))
    assert res.results[0].successful
    assert wait_for(lambda: 'camera off' in proc.output(), 60.0)
    # Images already on their way may still arrive; then none for 1 s of simulated time.
    assert wait_for(lambda: time.monotonic() - images.times[-1] > 1.0, 60.0)
    n = len(images)
    wait_sim_time(dough, 1.0)
    assert len(images) == n
    res = client.call(SetParameters, '/wam_sim/set_parameters', SetParameters.Request(parameters=[
        Parameter(name='camera_enabled', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                              bool_value=True))]))
    assert res.results[0].successful
    assert wait_for(lambda: len(images) > n + 3, 60.0)
    res = client.call(SetParameters, '/wam_sim/set_parameters',
                      SetParameters.Request(parameters=[_param('command_timeout', 1.0)]))
    assert not res.results[0].successful and 'read at start-up only' in res.results[0].reason
    assert proc.running
    stop_cleanly(proc)


def test_fast_mode_publishes_clock_and_sigterm_exits_cleanly(processes, client):
    proc = start_bridge(processes, real_time=False, camera_enabled=False)
    clock = client.collect('/clock', Clock, BEST_EFFORT)
    joints = client.collect('/wam/joint_states', JointState, RELIABLE)
    assert wait_for(lambda: len(clock) > 10 and len(joints) > 10, 60.0)

    def clock_time():
        c = clock.last.clock
        return c.sec + 1e-9 * c.nanosec

    c0, t0 = clock_time(), time.monotonic()
    assert wait_for(lambda: clock_time() > c0 + 2.0, 120.0)
    rtf = (clock_time() - c0) / (time.monotonic() - t0)
    # unpaced (its figure is printed, not asserted: it depends on the machine's load)
    print(f'as fast as possible: real-time factor {rtf:.2f} (with ROS publishing, camera off)')
    assert 'as fast as possible' in proc.output()
    # Same time base: every step publishes its joint states and /clock with one stamp.
    ticks = {c.clock.sec * 10**9 + c.clock.nanosec for c in list(clock.messages)}
    with joints.lock:
        joint_ns = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in joints.messages]
    assert len(ticks.intersection(joint_ns)) > 10, (sorted(ticks)[-3:], joint_ns[-3:])
    stop_cleanly(proc, signal.SIGTERM)
