"""Bags -> demonstrations -> X, A, b (tp_gmm_nodes.demonstrations) on real bags."""
from __future__ import annotations

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from tp_gmm_core.tasks import dataset_from_demos
from tp_gmm_nodes.bag_io import BagError, default_typestore
from tp_gmm_nodes.demonstrations import (
    DemoOptions,
    build_dataset,
    load_demonstration,
    load_demonstrations,
    normalize_pose_type,
)

from synthetic_bags import DEFAULT_START_NS, make_demos, write_demo_bag


@pytest.fixture(scope='module')
def demos():
    return make_demos(3, seed=11, duration=3.0, rate=100.0)


def test_datapoints_and_frames_match_the_demonstration(tmp_path, demos):
    demo = demos[0]
    bag = write_demo_bag(tmp_path / 'd', demo, joint_states=True)
    rec = load_demonstration(bag, DemoOptions(resample_rate=100.0), name='bags/d')
    assert rec.name == 'bags/d' and rec.state == 'complete' and rec.time_source == 'header'
    np.testing.assert_allclose(rec.t, demo.t, atol=1e-9)
    np.testing.assert_allclose(rec.x, demo.x, atol=1e-9)
    A, b = rec.frames()
    A_ref, b_ref = demo.dough.frame()
    np.testing.assert_allclose(A[:, 1], np.broadcast_to(A_ref, A[:, 1].shape), atol=1e-12)
    np.testing.assert_allclose(b[:, 1], np.broadcast_to(b_ref, b[:, 1].shape), atol=1e-12)
    np.testing.assert_array_equal(A[:, 0], np.broadcast_to(np.eye(4), A[:, 0].shape))
    assert np.all(b[:, 0] == 0)
    # Resampling at a lower rate: uniform grid from 0, interpolated positions.
    low = load_demonstration(bag, DemoOptions(resample_rate=20.0))
    np.testing.assert_allclose(np.diff(low.t), 0.05, atol=1e-12)
    assert low.t[0] == 0 and low.t[-1] <= demo.t[-1] + 1e-9
    np.testing.assert_allclose(
        low.x[::1], np.stack([np.interp(low.t, demo.t, demo.x[:, j]) for j in range(3)], 1)
    )
    raw = load_demonstration(bag, DemoOptions(resample_rate=0))
    assert raw.n == len(demo.t)


def test_dataset_equals_the_core_dataset_of_the_same_demonstrations(tmp_path, demos):
    bags = [write_demo_bag(tmp_path / f'd{i}', d, storage=('mcap', 'sqlite3')[i % 2]) for i,
            d in enumerate(demos)]
    ds = load_demonstrations(bags, DemoOptions(resample_rate=100.0))
    assert ds.rejected == [] and len(ds.demos) == 3
    X, A, b, lengths = build_dataset(ds.demos)
    Xr, Ar, br, lr = dataset_from_demos(demos)
    np.testing.assert_allclose(X, Xr, atol=1e-9)
    np.testing.assert_allclose(A, Ar, atol=1e-12)
    np.testing.assert_allclose(b, br, atol=1e-12)
    np.testing.assert_array_equal(lengths, lr)
    assert ds.n_datapoints == len(X)


@pytest.mark.parametrize('pose_type', ['geometry_msgs/msg/PoseWithCovarianceStamped',
                                       'geometry_msgs/msg/TransformStamped'])
def test_other_pose_types_and_topic_names(tmp_path, demos, pose_type):
    bag = write_demo_bag(tmp_path / 'd', demos[1], pose_type=pose_type,
                         tool_pose_topic='/robot/ee',
                         dough_pose_topic='/mocap/dough', storage='sqlite3')
    opts = DemoOptions(tool_pose_topic='/robot/ee', frame_topics=['', '/mocap/dough'],
                       pose_type=pose_type.rsplit('/', 1)[1], resample_rate=0)
    rec = load_demonstration(bag, opts)
    np.testing.assert_allclose(rec.x, demos[1].x, atol=1e-9)
    with pytest.raises(BagError, match=f'/robot/ee has type {pose_type}, expected '
                                       'geometry_msgs/msg/PoseStamped'):
        load_demonstration(bag, DemoOptions(tool_pose_topic='/robot/ee',
                                            frame_topics=['', '/mocap/dough']))


def test_time_source_and_dough_frame_modes(tmp_path, demos):
    demo = demos[2]
    unstamped = write_demo_bag(tmp_path / 'u', demo, header_stamps=False)
    rec = load_demonstration(unstamped, DemoOptions(resample_rate=0))
    assert rec.time_source == 'bag' and any('zero header stamps' in n for n in rec.notes)
    np.testing.assert_allclose(rec.t, demo.t, atol=1e-9)
    # The detector sees the dough only 1 s after the start: 'start' takes the first pose.
    late = write_demo_bag(tmp_path / 'late', demo, dough_delay=1.0)
    rec = load_demonstration(late, DemoOptions(frame_modes=['start', 'start']))
    dough = rec.frame_poses[1]
    assert dough.position.shape == (1, 3) and np.all(dough.index == 0)
    rec = load_demonstration(late, DemoOptions(frame_modes=['start', 'latest'],
                                               resample_rate=10.0))
    dough = rec.frame_poses[1]
    assert dough.position.shape[0] > 1
    assert np.all(np.diff(dough.index) >= 0)
    with pytest.raises(ValueError, match='frame_modes'):
        DemoOptions(frame_modes=['start', 'median'])
    # A detector stamping with another clock (wall time vs sim time): refused, bag times suggested.
    skewed = write_demo_bag(tmp_path / 'skew', demo, dough_stamp_offset=-1.6e9)
    with pytest.raises(BagError, match=r'header times of /dough/pose and /wam/tool_pose are '
                                       r'1.6e\+09 s apart.*time_source:=bag'):
        load_demonstration(skewed)
    assert load_demonstration(skewed, DemoOptions(time_source='bag')).n > 0
    assert normalize_pose_type('geometry_msgs/PoseStamped') == 'geometry_msgs/msg/PoseStamped'
    with pytest.raises(ValueError, match='not supported'):
        normalize_pose_type('nav_msgs/msg/Odometry')


def _bag_with_empty_dough_topic(path, demo):
    ts = default_typestore()
    src = write_demo_bag(path.with_name('src'), demo, dough_pose_topic=None)
    from tp_gmm_nodes.bag_io import read_bag
    msgs = read_bag(src).topic('/wam/tool_pose')
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        tool = w.add_connection('/wam/tool_pose', 'geometry_msgs/msg/PoseStamped', typestore=ts)
        w.add_connection('/dough/pose', 'geometry_msgs/msg/PoseStamped', typestore=ts)
        for m in msgs:
            w.write(tool, m.timestamp, ts.serialize_cdr(m.msg, m.msgtype))
    return path


def test_each_bad_bag_is_rejected_with_its_reason(tmp_path, demos):
    demo = demos[0]
    cases = {
        'no_dough_topic': (write_demo_bag(tmp_path / 'a', demo, dough_pose_topic=None),
                           r'no topic /dough/pose in the bag \(frame dough; topics: '
                           r'/wam/tool_pose\)'),
        'empty_dough': (_bag_with_empty_dough_topic(tmp_path / 'b', demo),
                        'no messages on /dough/pose'),
        'nan_tool': (write_demo_bag(tmp_path / 'c', demo, nan_tool_indices=[100, 101]),
                     r'2 of 301 poses on /wam/tool_pose hold NaN or infinite positions '
                     r'\(first at 1.000 s\)'),
        'nan_dough': (write_demo_bag(tmp_path / 'd', demo, nan_dough=True),
                      'frames with NaN: 1 of 46 poses on /dough/pose hold NaN'),
    }
    for name, (bag, reason) in cases.items():
        with pytest.raises(BagError, match=reason) as info:
            load_demonstration(bag, name=f'bags/{name}')
        assert str(info.value).startswith(f'bags/{name}: ')
    with pytest.raises(BagError, match=r'only 4 datapoints after resampling at 1 Hz over 3.000 s '
                                       r'\(min_demo_datapoints=10\)'):
        load_demonstration(write_demo_bag(tmp_path / 'good', demo), DemoOptions(resample_rate=1.0))


def test_non_unit_quaternion_and_single_instant(tmp_path, demos):
    ts = default_typestore()
    demo = demos[0]
    src = write_demo_bag(tmp_path / 'src', demo)
    from tp_gmm_nodes.bag_io import read_bag
    read = read_bag(src)
    with Writer(tmp_path / 'q', version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection(t, 'geometry_msgs/msg/PoseStamped',
                                     typestore=ts) for t in read.messages}
        for topic, msgs in read.messages.items():
            for m in msgs:
                if topic == '/dough/pose':
                    m.msg.pose.orientation.w = 2.0
                w.write(conns[topic], m.timestamp, ts.serialize_cdr(m.msg, m.msgtype))
    with pytest.raises(BagError, match='non-unit quaternion'):
        load_demonstration(tmp_path / 'q')
    short = write_demo_bag(tmp_path / 'one', make_demos(1, duration=0.001, rate=100.0)[0])
    with pytest.raises(BagError, match='one instant'):
        load_demonstration(short)


def test_durations_far_from_the_median_are_rejected(tmp_path):
    short = make_demos(3, seed=2, duration=3.0, rate=50.0)
    long = make_demos(1, seed=3, duration=12.0, rate=50.0)
    bags = [write_demo_bag(tmp_path / f'd{i}', d) for i, d in enumerate(short + long)]
    ds = load_demonstrations(bags, name=lambda p: f'bags/{p.name}')
    assert [d.name for d in ds.demos] == ['bags/d0', 'bags/d1', 'bags/d2']
    assert len(ds.rejected) == 1 and ds.rejected[0][0] == 'bags/d3'
    assert 'duration 12.00 s is 4.0x longer than the median 3.00 s' in ds.rejected[0][1]
    ds = load_demonstrations(bags, DemoOptions(max_duration_ratio=0))
    assert len(ds.demos) == 4


def test_interrupted_bags_are_skipped_unless_allowed(tmp_path, demos):
    bag = write_demo_bag(tmp_path / 'd', demos[0])
    (bag / 'metadata.yaml').unlink()         # what a crash between chunks and close leaves
    with pytest.raises(BagError, match='recording interrupted.*use_incomplete_bags:=true'):
        load_demonstration(bag)
    rec = load_demonstration(bag, DemoOptions(use_incomplete_bags=True))
    assert rec.state == 'interrupted' and rec.n > 0 and any('interrupted' in n for n in rec.notes)


def test_options_are_validated():
    for bad in (dict(tool_pose_topic='wam/tool_pose'), dict(frame_topics=['', '/wam/tool_pose']),
                dict(time_source='wall'), dict(resample_rate=-1.0),
                dict(resample_rate=float('nan')),
                dict(min_demo_datapoints=1), dict(max_duration_ratio=0.5),
                dict(pose_type='Odometry')):
        with pytest.raises(ValueError):
            DemoOptions(**bad)
    assert DemoOptions(frame_pose_type='').frame_pose_type == 'geometry_msgs/msg/PoseStamped'
    assert DEFAULT_START_NS > 0
