"""``docker stop`` of the containers of docker/ (issue 15, point 3), without a Docker engine.

Each container's command (the image's entrypoint, docker/entrypoint.sh, with the command of
compose.yaml or the Dockerfile's CMD) runs as PID 1 of its own PID namespace over a colcon
install of the workspace, and is stopped as ``docker stop`` stops it (``container.py``): the
stop signal the image or compose declares, then SIGKILL after the grace period. Checked: the
process exits by itself, with 0 for the nodes, and a bag being recorded is complete
(metadata.yaml, readable with rosbags). A ``ros2`` on PATH behaves as ros2run 0.32.2 does
(``ros2run_standin.py``), so a ``ros2 run`` command would fail these tests as it fails in
Docker: it is PID 1, has no handler for SIGTERM, and is SIGKILLed with the node under it.

What this cannot show: Docker's own signal delivery and its exit-code reporting, the image's
/opt/ros/jazzy (the venv's pip-installed ROS stands in for it) and Python 3.12.
"""
from __future__ import annotations

import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest
import yaml
from colcon_build import colcon_install
from container import DOCKER_STOP_GRACE, Container
from geometry_msgs.msg import PoseStamped
from rclpy.duration import Duration
from std_srvs.srv import Trigger

from ros_helpers import Repeater, RosClient, wait_for

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(os.geteuid() != 0, reason='unshare --pid needs root')]

REPO = Path(__file__).resolve().parents[1]
DOCKER = REPO / 'docker'
COMPOSE = yaml.safe_load((DOCKER / 'compose.yaml').read_text())
DOCKERFILE = (DOCKER / 'Dockerfile').read_text()
NODE_SERVICES = ['wam_sim', 'dough_detector', 'trainer', 'reproducer']


def _dockerfile(instruction: str) -> str | None:
    found = re.findall(rf'^{instruction}\s+(.+)$', DOCKERFILE, flags=re.M)
    return found[-1].strip() if found else None


def _stop_signal(service: str | None) -> signal.Signals:
    """What ``docker stop`` sends: compose's stop_signal, else the STOPSIGNAL, else SIGTERM."""
    name = (COMPOSE['services'][service].get('stop_signal') if service else None) \
        or _dockerfile('STOPSIGNAL') or 'SIGTERM'
    return signal.Signals[name if name.startswith('SIG') else f'SIG{name}']


def _grace(service: str | None) -> float:
    text = COMPOSE['services'][service].get('stop_grace_period') if service else None
    if text is None:
        return DOCKER_STOP_GRACE
    value = re.fullmatch(r'(\d+(?:\.\d+)?)s', str(text))
    assert value, f'stop_grace_period {text!r}: write it in seconds, e.g. 30s'
    return float(value.group(1))


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    return colcon_install(tmp_path_factory)


@pytest.fixture
def image(install, ros_env, tmp_path):
    """Environment and paths standing in for the image: /opt/ros/jazzy, /ws/install, /data."""
    venv = Path(sys.prefix)
    ros_setup = tmp_path / 'ros_setup.bash'          # what /opt/ros/jazzy/setup.bash sets
    ros_setup.write_text(f'export AMENT_PREFIX_PATH={venv}\nexport PATH={venv / "bin"}:$PATH\n')
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    ros2 = bin_dir / 'ros2'
    ros2.write_text(f'#!/bin/sh\nexec {sys.executable} '
                    f'{Path(__file__).parent / "support" / "ros2run_standin.py"} "$@"\n')
    ros2.chmod(0o755)
    data = tmp_path / 'data'
    data.mkdir()
    env = dict(ros_env, ROS_SETUP=str(ros_setup),
               WORKSPACE_SETUP=str(install / 'setup.bash'),
               PATH=f'{bin_dir}:{ros_env.get("PATH", "")}')
    env.pop('PYTHONPATH', None)
    env.pop('AMENT_PREFIX_PATH', None)
    return {'env': env, 'install': install, 'data': data, 'logs': tmp_path}


def _in_image(arg: str, image: dict) -> str:
    """A path of the image (/ws/install, /data) as the test's stand-in for it."""
    if arg.startswith('/ws/install/'):
        return str(image['install']) + arg[len('/ws/install'):]
    return re.sub(r'(^|:=)/data(?=/|$)', lambda m: m.group(1) + str(image['data']), arg)


def _start(image: dict, command: list[str], name: str) -> Container:
    cmd = [str(DOCKER / 'entrypoint.sh'), *(_in_image(a, image) for a in command)]
    return Container(cmd, env=image['env'], log_path=image['logs'] / f'{name}.log',
                     cwd=image['data'])


def _short(cmdline: str) -> str:
    """A PID 1 command line with its paths cut to their names."""
    return ' '.join(Path(w).name for w in cmdline.split()[:3])


def _wait_spinning(client: RosClient, node: str, timeout: float = 60.0) -> bool:
    """True once ``node`` answers a parameter request: constructed, and spinning."""
    from rclpy.parameter_client import AsyncParameterClient
    params = AsyncParameterClient(client.node, node)
    deadline = time.monotonic() + timeout
    if not params.wait_for_services(timeout_sec=timeout):
        return False
    # Asked again every 2 s: a response sent before the node has matched this client's reply
    # reader is dropped ("failed to send response (timeout)", seen under load).
    while time.monotonic() < deadline:
        future = params.get_parameters(['use_sim_time'])
        if wait_for(future.done, 2.0):
            return future.result() is not None
    return False


class _SimClock(Repeater):
    """Publishes /clock as the wam_sim service does (the compose nodes run on sim time: without
    /clock their timers stand still, and the recorder would not subscribe to late topics)."""

    def __init__(self, client: RosClient, period: float = 0.01) -> None:
        from rosgraph_msgs.msg import Clock
        self._msg, self._ns = Clock(), 0
        super().__init__(client.publisher('/clock', Clock), self._next, period)

    def _next(self):
        self._ns += int(self.period * 1e9)
        self._msg.clock.sec, self._msg.clock.nanosec = divmod(self._ns, 1_000_000_000)
        return self._msg


def _pose(i: int) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = 'wam_base'
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + i // 100, (i % 100) * 10_000_000
    msg.pose.position.x, msg.pose.orientation.w = 0.4 + 1e-4 * i, 1.0
    return msg


def test_docker_stop_of_the_recorder_while_recording_leaves_a_complete_bag(image, ros_context):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    service = COMPOSE['services']['demo_recorder']
    client = RosClient(ros_context, 'stop_test')
    clock = _SimClock(client)
    tool = client.publisher('/wam/tool_pose', PoseStamped)
    box = _start(image, service['command'], 'demo_recorder')
    try:
        assert wait_for(lambda: 'subscribed to /wam/tool_pose' in box.output(), 60), box.output()
        res = client.call(Trigger, '/demo_recorder/start')
        assert res.success, res.message
        bag = image['data'] / re.search(r'recording (\S+?):', res.message).group(1)
        for i in range(300):
            tool.publish(_pose(i))
        assert tool.wait_for_all_acked(Duration(seconds=20))
        pid1 = box.pid1_command()
        stopped = box.docker_stop(_stop_signal('demo_recorder'), _grace('demo_recorder'))
    finally:
        clock.stop()
        client.close()
        box.kill()
    print(f'demo_recorder (PID 1: {_short(pid1)}): docker stop '
          f'({_stop_signal("demo_recorder").name}) -> exit {stopped.returncode} after '
          f'{stopped.seconds:.2f} s, SIGKILLed: {stopped.killed}')
    assert not stopped.killed and stopped.returncode == 0, box.output()[-3000:]
    assert (bag / 'metadata.yaml').is_file(), sorted(p.name for p in bag.iterdir())
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        poses = [reader.deserialize(raw, c.msgtype) for c, _, raw in
                 reader.messages([c for c in reader.connections if c.topic == '/wam/tool_pose'])]
    assert [p.pose.position.x for p in poses] == [_pose(i).pose.position.x for i in range(300)]


@pytest.mark.parametrize('service', NODE_SERVICES)
def test_docker_stop_of_a_node_container_exits_0(service, image, ros_context):
    client = RosClient(ros_context, f'stop_test_{service}')
    box = _start(image, COMPOSE['services'][service]['command'], service)
    try:
        # (a stop signal during the node's constructor is another matter: see docker/README.md)
        assert _wait_spinning(client, service), box.output()
        pid1 = box.pid1_command()
        stopped = box.docker_stop(_stop_signal(service), _grace(service))
    finally:
        client.close()
        box.kill()
    print(f'{service} (PID 1: {_short(pid1)}): docker stop ({_stop_signal(service).name}) -> exit '
          f'{stopped.returncode} after {stopped.seconds:.2f} s, SIGKILLed: {stopped.killed}')
    assert not stopped.killed and stopped.returncode == 0, box.output()[-3000:]
    assert 'Traceback' not in box.output(), box.output()[-3000:]
    if service == 'wam_sim':    # it says at start-up what the camera frames will cost
        from wam_sim_bridge.pybullet_support import describe_numpy_support
        assert describe_numpy_support() in box.output()


@pytest.mark.sim
@pytest.mark.slow
def test_docker_stop_of_the_demo_closes_the_bag_being_recorded(image):
    """The image's default command (the whole demo) stopped during a demonstration."""
    cmd = json.loads(_dockerfile('CMD'))
    box = _start(image, cmd, 'demo')
    try:
        # stopped while the second demonstration is being recorded
        bags = image['data'] / 'bags'
        assert wait_for(lambda: len([p for p in bags.glob('*/*') if p.is_dir()]) == 2, 240,
                        interval=0.2), box.output()
        stopped = box.docker_stop(_stop_signal(None), _grace(None))
    finally:
        box.kill()
    print(f'demo: docker stop ({_stop_signal(None).name}) -> exit {stopped.returncode} after '
          f'{stopped.seconds:.2f} s, SIGKILLed: {stopped.killed}\n{box.output()[-1500:]}')
    assert not stopped.killed, box.output()[-3000:]
    bags = sorted(p for p in (image['data'] / 'bags').glob('*/*') if p.is_dir())
    assert len(bags) == 2, bags
    for bag in bags:
        assert (bag / 'metadata.yaml').is_file(), f'{bag.name} left unfinished'
