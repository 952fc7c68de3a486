"""Bags as Jazzy's ``ros2 bag record -a`` writes them: service events and types outside the
typestore, in mcap and sqlite3 (tests/support/rosbag2_record.py makes them)."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_nodes.bag_io import inspect_bag, read_bag, recover_bag
from tp_gmm_nodes.bag_io.cli import main as bag_io_main
from tp_gmm_nodes.demonstrations import load_demonstration

from rosbag2_record import cell_share, record_all_extras, rosbag2_definition
from synthetic_bags import make_demos, write_demo_bag

STORAGES = ('mcap', 'sqlite3')
SECTION = '=' * 80 + '\n'      # rosbag2's line before each section of a definition
POSES = ['/wam/tool_pose', '/dough/pose']
IGNORED = {   # topic -> what its reason says
    '/demo_recorder/start/_service_event': 'service events',
    '/trainer/set_parameters/_service_event': 'service events',
    '/cell/calibrate/_service_event': 'service events',
    '/roll/_action/feedback': "no definition stored (encoding 'unknown'",
    '/vendor/status': 'no definition stored',
}


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    return cell_share(tmp_path_factory.mktemp('cell_prefix'))


@pytest.fixture(scope='module')
def extras(prefix):
    return record_all_extras(prefix)


@pytest.fixture(scope='module')
def demo():
    return make_demos(1, seed=3)[0]


def _bag(tmp_path, demo, extras, storage, name='rec'):
    return write_demo_bag(tmp_path / f'{name}_{storage}', demo, storage=storage,
                          extra_topics=[e for e in extras if storage in e.storages])


def test_the_generator_writes_rosbag2s_definitions(prefix):
    """The definitions the test bags hold, in the forms rosbag2 (Jazzy) writes."""
    encoding, text = rosbag2_definition('std_srvs/srv/Trigger_Event')
    assert encoding == 'unknown' and text.startswith(SECTION + 'SRV: std_srvs/srv/Trigger\n---\n')
    encoding, text = rosbag2_definition('rcl_interfaces/srv/SetParameters_Event')
    assert encoding == 'ros2msg' and text.startswith(SECTION + 'SRV: rcl_interfaces/srv/'
                                                               'SetParameters\n')
    assert '\n' + SECTION + 'MSG: rcl_interfaces/Parameter\n' in text
    assert '\n' + SECTION + 'MSG: rcl_interfaces/ParameterValue\n' in text
    encoding, text = rosbag2_definition('cell_interfaces/srv/Calibrate_Event',
                                        prefixes=[prefix])
    assert encoding == 'ros2idl'
    assert ('MSG: cell_interfaces/Offset\n\n' + SECTION + 'IDL: cell_interfaces/Offset\nmodule'
            in text)
    assert rosbag2_definition('cell_interfaces/action/Roll_FeedbackMessage',
                              prefixes=[prefix]) == ('unknown', '')
    assert rosbag2_definition('vendor_msgs/msg/Status') == ('', '')
    encoding, text = rosbag2_definition('geometry_msgs/msg/PoseStamped')
    assert encoding == 'ros2msg' and '\n' + SECTION + 'MSG: std_msgs/Header\n' in text


@pytest.mark.parametrize('storage', STORAGES)
def test_a_recorded_bag_is_complete_and_lists_what_it_ignores(tmp_path, demo, extras, storage):
    bag = _bag(tmp_path, demo, extras, storage)
    summary = inspect_bag(bag)
    assert summary.state == 'complete' and summary.note == '', summary.note
    expected = {e.topic: len(e.messages) for e in extras if storage in e.storages}
    for topic, count in expected.items():
        assert summary.topics[topic].count == count
    ignored = {t: IGNORED[t] for t in IGNORED if t in expected}
    assert set(summary.ignored) == set(ignored)
    for topic, says in ignored.items():
        reason = summary.ignored[topic]
        assert reason.startswith(says) and '\n' not in reason and len(reason) < 100, reason
    # Only the topics asked for are decoded: the poses, exactly.
    read = read_bag(bag, POSES)
    assert set(read.messages) == set(POSES)
    got = np.array([[m.msg.pose.position.x, m.msg.pose.position.y, m.msg.pose.position.z]
                    for m in read.topic('/wam/tool_pose')])
    np.testing.assert_array_equal(got, demo.x)
    # Everything that can be decoded is: the user's own type from the bag's definition.
    everything = read_bag(bag)
    assert set(everything.messages) == set(expected) - set(ignored) | set(POSES)
    grip = [m.msg.opening for m in everything.topic('/gripper/state')]
    assert grip == pytest.approx([0.0, 0.01, 0.02, 0.03])
    assert [m.msg.msg for m in everything.topic('/rosout')] == ['line 0', 'line 1', 'line 2']


@pytest.mark.parametrize('storage', STORAGES)
@pytest.mark.parametrize('which', range(7))
def test_each_kind_of_recorded_topic_alone_leaves_the_demonstration_usable(tmp_path, demo,
                                                                           extras, storage,
                                                                           which):
    extra = extras[which]
    if storage not in extra.storages:
        pytest.skip(f'{extra.topic}: rosbag2 writes its empty encoding only in sqlite3')
    bag = write_demo_bag(tmp_path / 'one', demo, storage=storage, extra_topics=[extra])
    d = load_demonstration(bag)
    assert d.state == 'complete' and d.n == 201
    if extra.topic in IGNORED:
        (note,) = d.notes
        assert note.startswith(f'ignored {extra.topic} ({extra.msgtype}): {IGNORED[extra.topic]}')
        assert list(d.ignored) == [f'{extra.topic} ({extra.msgtype})']
    else:
        assert d.notes == [] and d.ignored == {}


def test_bag_io_info_lists_every_topic_and_marks_the_ignored_ones(tmp_path, demo, extras,
                                                                   capsys):
    bags = [_bag(tmp_path, demo, extras, s) for s in STORAGES]
    assert bag_io_main(['info', *map(str, bags)]) == 0
    out = capsys.readouterr()
    assert out.err == ''
    for bag, storage in zip(bags, STORAGES):
        assert f'{bag}: complete, {storage}' in out.out
    lines = out.out.splitlines()
    for topic in IGNORED:
        marked = [ln for ln in lines if ln.strip().startswith(topic + ' ')]
        assert marked and all('[ignored: ' in ln for ln in marked), (topic, marked)
    for topic in ('/wam/tool_pose', '/gripper/state', '/rosout'):
        marked = [ln for ln in lines if ln.strip().startswith(topic + ' ')]
        assert len(marked) == 2 and not any('ignored' in ln for ln in marked)


def test_an_interrupted_recorded_bag_recovers_every_decodable_topic(tmp_path, demo, extras):
    bag = _bag(tmp_path, demo, extras, 'mcap')
    (bag / 'metadata.yaml').unlink()
    before = inspect_bag(bag)
    assert before.state == 'interrupted'
    assert before.note == ('no metadata.yaml (recording interrupted?); read the mcap file '
                           f'directly: {before.message_count} messages')
    fixed = recover_bag(bag)
    assert fixed.state == 'complete'
    assert set(fixed.ignored) == {t for t in IGNORED if t != '/vendor/status'}
    again = inspect_bag(fixed.path)
    assert again.state == 'complete' and again.ignored == {}
    for topic in ('/wam/tool_pose', '/dough/pose', '/gripper/state', '/rosout'):
        assert again.topics[topic].count == before.topics[topic].count
    assert [m.msg.opening for m in read_bag(fixed.path).topic('/gripper/state')] == \
        pytest.approx([0.0, 0.01, 0.02, 0.03])
