"""The recorder's logic without ROS (tp_gmm_nodes.recording): bags per start/stop, latched
topics."""

from __future__ import annotations

import pytest

from tp_gmm_nodes.bag_io import default_typestore, inspect_bag, read_bag
from tp_gmm_nodes.recording import Recorder, find_interrupted_bags

POSE = 'geometry_msgs/msg/PoseStamped'
STRING = 'std_msgs/msg/String'


def _pose(i):
    ts = default_typestore()
    T = ts.types
    msg = T[POSE](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=1, nanosec=i), frame_id='w'
        ),
        pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=float(i), y=0.0, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return ts.serialize_cdr(msg, POSE)


def _string(text):
    ts = default_typestore()
    return ts.serialize_cdr(ts.types[STRING](data=text), STRING)


def test_one_bag_per_start_stop_with_only_messages_in_between(tmp_path):
    rec = Recorder('bags', data_root=tmp_path, topics=['/wam/tool_pose', '/dough/pose',
                                                       '/wam/mode_state'])
    rec.add_topic('/wam/tool_pose', POSE)
    rec.add_topic('/wam/mode_state', STRING, latched=True)
    rec.on_message('/wam/mode_state', _string('hold'), 1)
    rec.on_message('/wam/tool_pose', _pose(0), 2)           # before start: dropped
    rec.on_message('/unknown', b'xx', 2)                     # not registered: ignored
    assert rec.stop() == (False, 'not recording; call start first')
    ok, msg = rec.start(10**9)
    assert (
        ok and msg.startswith('recording bags/demo_') and 'no publisher yet for /dough/pose' in msg
    )
    assert rec.start(10**9)[0] is False
    for i in range(1, 11):
        rec.on_message('/wam/tool_pose', _pose(i), 10**9 + i * 10**7)
    rec.add_topic('/dough/pose', POSE)                       # a publisher appears mid-recording
    rec.on_message('/dough/pose', _pose(99), 10**9 + 5 * 10**7)
    path = rec.current
    ok, msg = rec.stop()
    assert ok and msg.startswith(f'closed bags/{path.name}: 12 messages over 0.10 s')
    assert '/wam/tool_pose: 10 at 100.0 Hz' in msg
    read = read_bag(path)
    assert [m.msg.pose.position.x for m in read.topic('/wam/tool_pose')] == [
        float(i) for i in range(1, 11)
    ]
    assert [m.msg.data for m in read.topic('/wam/mode_state')] == [
        'hold'
    ]  # latched value at the start
    assert len(read.topic('/dough/pose')) == 1
    # A second demonstration: a new bag, the first untouched.
    assert rec.start(2 * 10**9)[0]
    second = rec.current
    rec.on_message('/wam/tool_pose', _pose(1), 2 * 10**9 + 1)
    ok, msg = rec.stop()
    assert ok and second != path and second.name > path.name
    assert '; no messages on /dough/pose' in msg
    assert inspect_bag(path).message_count == 12 and inspect_bag(second).message_count == 2


def test_shutdown_closes_the_open_bag_and_refusals(tmp_path):
    rec = Recorder(tmp_path / 'bags', data_root=tmp_path)
    assert rec.shutdown() is None
    rec.add_topic('/wam/tool_pose', POSE)
    rec.start(0)
    rec.on_message('/wam/tool_pose', _pose(1), 5)
    path = rec.current
    assert rec.shutdown().startswith('closed ')
    assert inspect_bag(path).state == 'complete' and not rec.recording
    with pytest.raises(ValueError, match='outside data_root'):
        Recorder('../outside', data_root=tmp_path)
    with pytest.raises(ValueError, match='prefix'):
        Recorder('bags', data_root=tmp_path, prefix='a/b')
    with pytest.raises(ValueError, match='not in the ROS2_JAZZY typestore'):
        rec.add_topic('/x', 'custom_pkg/msg/Thing')
    with pytest.raises(ValueError, match='registered as'):
        rec.add_topic('/wam/tool_pose', STRING)


def test_interrupted_bags_are_found(tmp_path):
    rec = Recorder('bags', data_root=tmp_path, flush_interval=1e6)
    rec.add_topic('/wam/tool_pose', POSE)
    rec.start(0)
    for i in range(5):
        rec.on_message('/wam/tool_pose', _pose(i), i)
    rec.flush()
    live = rec.current
    assert find_interrupted_bags(tmp_path / 'bags') == []  # being recorded, not interrupted
    rec.writer._writer.abort()  # what SIGKILL leaves (no index, no metadata)
    rec.writer._release_lock()
    rec.writer = None
    found = find_interrupted_bags(tmp_path / 'bags')
    assert [b.path for b in found] == [live] and found[0].message_count == 5
    assert find_interrupted_bags(tmp_path / 'missing') == []


def test_a_new_task_is_recorded_by_configuration_only(tmp_path):
    """Three pose topics of another task, set in the recorder's YAML as a user would."""
    from ruamel.yaml import YAML

    from tp_gmm_nodes.demonstrations import DemoOptions, load_demonstration
    from tp_gmm_nodes.recording import RecorderConfig
    yaml_text = ('demo_recorder:\n  ros__parameters:\n    bag_dir: place_bags\n'
                 '    topics: [/arm/tool_pose, /fixture/pose, /target/pose]\n')
    params = YAML(typ='safe').load(yaml_text)['demo_recorder']['ros__parameters']
    config = RecorderConfig.from_mapping({**params, 'data_root': str(tmp_path)})
    rec = Recorder(config.bag_dir, data_root=config.data_root, topics=config.topics)
    assert rec.waiting() == ['/arm/tool_pose', '/fixture/pose', '/target/pose']
    for topic in config.topics:                 # what the node does once a publisher appears
        rec.add_topic(topic, POSE)
    assert rec.start(10**9)[0]
    for i in range(20):
        rec.on_message('/arm/tool_pose', _pose(i), 10**9 + i * 10**7)
        if i % 5 == 0:
            rec.on_message('/fixture/pose', _pose(100 + i), 10**9 + i * 10**7)
            rec.on_message('/target/pose', _pose(200 + i), 10**9 + i * 10**7)
    path = rec.current
    ok, msg = rec.stop()
    assert ok and '/arm/tool_pose: 20 at 100.0 Hz, /fixture/pose: 4' in msg, msg
    summary = inspect_bag(path)
    assert {t: (s.msgtype, s.count) for t, s in summary.topics.items()} == {
        '/arm/tool_pose': (POSE, 20), '/fixture/pose': (POSE, 4), '/target/pose': (POSE, 4)}
    demo = load_demonstration(path, DemoOptions(
        tool_pose_topic='/arm/tool_pose', frame_names=['robot', 'fixture', 'target'],
        frame_topics=['', '/fixture/pose', '/target/pose'], frame_modes=['start', 'latest',
                                                                          'latest'],
        resample_rate=0, time_source='bag'))          # _pose stamps are not times
    assert demo.n == 20 and demo.frame_pose('target', 19)[0][0] == 215.0
