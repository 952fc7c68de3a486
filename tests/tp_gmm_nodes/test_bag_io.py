"""Bag writing and reading (tp_gmm_nodes.bag_io) on real files: mcap, sqlite3, crashes, damage."""
from __future__ import annotations

import datetime as dt
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML

from tp_gmm_nodes.bag_io import (
    BagError,
    DemoBagWriter,
    default_typestore,
    find_bags,
    inspect_bag,
    is_recording,
    lock_path_for,
    make_qos,
    next_bag_path,
    read_bag,
    recover_bag,
)
from tp_gmm_nodes.paths import resolve_under_root

from synthetic_bags import make_demos, write_demo_bag

POSE = 'geometry_msgs/msg/PoseStamped'


def _pose_bytes(i: int) -> bytes:
    ts = default_typestore()
    T = ts.types
    msg = T[POSE](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=i // 1000, nanosec=(i % 1000) * 1_000_000),
            frame_id='wam_base',
        ),
        pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=float(i), y=0.0, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return ts.serialize_cdr(msg, POSE)


def test_writer_roundtrip_is_a_standard_rosbag2_v9_mcap_bag(tmp_path):
    path = tmp_path / 'demo'
    qos = make_qos(reliability=1, durability=2, depth=100)
    with DemoBagWriter(path, custom_data={'who': 'test'}) as w:
        w.add_topic('/wam/tool_pose', POSE, offered_qos=[qos])
        w.add_topic('/wam/tool_pose', POSE)          # idempotent
        assert is_recording(path) and lock_path_for(path).exists()
        for i in range(50):
            w.write('/wam/tool_pose', 10**9 + i * 2_000_000, _pose_bytes(i))
    assert not lock_path_for(path).exists() and not is_recording(path)
    meta = YAML(typ='safe').load((path / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information'
    ]
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['demo.mcap'] and meta['message_count'] == 50
    topic = meta['topics_with_message_count'][0]
    assert topic['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    assert topic['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert meta['custom_data']['who'] == 'test'
    # Plain rosbags reads it (what ros2 bag relies on: metadata + mcap summary).
    with AnyReader([path], default_typestore=default_typestore()) as reader:
        xs = [reader.deserialize(raw, c.msgtype).pose.position.x for c, _,
              raw in reader.messages()]
    assert xs == [float(i) for i in range(50)]
    read = read_bag(path)
    assert read.summary.state == 'complete' and read.summary.storage == 'mcap'
    assert [m.msg.pose.position.x for m in read.topic('/wam/tool_pose')] == xs
    assert read.summary.topics['/wam/tool_pose'].rate == pytest.approx(500.0)


def test_writer_never_overwrites(tmp_path):
    path = tmp_path / 'demo'
    path.mkdir()
    with pytest.raises(BagError, match='never overwritten'):
        DemoBagWriter(path).open()
    with pytest.raises(ValueError, match='flush_interval'):
        DemoBagWriter(tmp_path / 'x', flush_interval=0)
    w = DemoBagWriter(tmp_path / 'other').open()
    with pytest.raises(ValueError, match='not in the ROS2_JAZZY typestore'):
        w.add_topic('/x', 'my_pkg/msg/Unknown')
    with pytest.raises(ValueError, match='call add_topic first'):
        w.write('/y', 0, b'')
    w.close()


def test_next_bag_path_increments_and_never_collides(tmp_path):
    now = dt.datetime(2025, 1, 2, 3, 4, 5)
    first = next_bag_path(tmp_path, now=now)
    assert first.name == 'demo_20250102_030405_001'
    first.mkdir()
    second = next_bag_path(tmp_path, now=now)
    assert second.name == 'demo_20250102_030405_002'
    lock_path_for(second).write_text('1')           # a recording in progress holds the name
    assert next_bag_path(tmp_path, now=now).name == 'demo_20250102_030405_003'
    assert next_bag_path(tmp_path, now=dt.datetime(2026, 1, 1)).name.endswith('_003')
    with pytest.raises(ValueError, match='prefix'):
        next_bag_path(tmp_path, '../evil')


_CRASHING_WRITER = textwrap.dedent('''
    import os, sys
    from tp_gmm_nodes.bag_io import DemoBagWriter, default_typestore
    ts = default_typestore()
    T = ts.types

    def pose(i):
        msg = T['geometry_msgs/msg/PoseStamped'](
            header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=0,
            nanosec=i), frame_id='w'),
            pose=T['geometry_msgs/msg/Pose'](position=T['geometry_msgs/msg/Point'](x=float(i),
            y=0.0, z=0.0),
                                             orientation=T['geometry_msgs/msg/Quaternion'](x=0.0,
                                             y=0.0, z=0.0, w=1.0)))
        return ts.serialize_cdr(msg, 'geometry_msgs/msg/PoseStamped')

    flushed, unflushed = int(sys.argv[2]), 40
    w = DemoBagWriter(sys.argv[1], flush_interval=1e6).open()
    w.add_topic('/wam/tool_pose', 'geometry_msgs/msg/PoseStamped')
    for i in range(flushed + unflushed):
        w.write('/wam/tool_pose', 10**9 + i * 2_000_000, pose(i))
        if i == flushed - 1:
            w.flush()
    print('written', flush=True)
    os.kill(os.getpid(), 9)
''')


def _crash_writer(tmp_path, path, flushed):
    proc = subprocess.run([sys.executable, '-c', _CRASHING_WRITER, str(path), str(flushed)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == -9, proc.stderr
    assert 'written' in proc.stdout


def test_sigkilled_writer_leaves_a_bag_readable_up_to_the_last_flush(tmp_path):
    earlier = write_demo_bag(tmp_path / 'bags' / 'demo_001', make_demos(1)[0])
    bag = tmp_path / 'bags' / 'demo_002'
    _crash_writer(tmp_path, bag, flushed=120)
    assert not (bag / 'metadata.yaml').exists()
    assert lock_path_for(bag).exists() and not is_recording(bag)   # the lock died with the process
    assert inspect_bag(earlier).state == 'complete'
    read = read_bag(bag)
    assert read.summary.state == 'interrupted'
    assert (
        'recording interrupted' in read.summary.note
        and '120 messages recovered' in read.summary.note
    )
    xs = [m.msg.pose.position.x for m in read.topic('/wam/tool_pose')]
    assert xs == [float(i) for i in range(120)]      # exactly the flushed prefix, in order
    with pytest.raises(BagError, match='recording interrupted'):
        read_bag(bag, allow_incomplete=False)
    # A complete copy, never overwriting.
    fixed = recover_bag(bag)
    assert fixed.path.name == 'demo_002_recovered' and fixed.state == 'complete'
    again = read_bag(fixed.path)
    assert again.summary.state == 'complete'
    assert [m.msg.pose.position.x for m in again.topic('/wam/tool_pose')] == xs
    with pytest.raises(BagError, match='never overwritten'):
        recover_bag(bag)
    with pytest.raises(BagError, match='nothing to recover'):
        recover_bag(earlier)


def test_bag_being_recorded_is_reported_not_read(tmp_path):
    w = DemoBagWriter(tmp_path / 'live', flush_interval=1e6).open()
    w.add_topic('/wam/tool_pose', POSE)
    for i in range(10):
        w.write('/wam/tool_pose', 10**9 + i, _pose_bytes(i))
    w.flush()
    assert inspect_bag(tmp_path / 'live').state == 'recording'
    with pytest.raises(BagError, match='being recorded now'):
        read_bag(tmp_path / 'live')
    w.close()
    assert read_bag(tmp_path / 'live').summary.state == 'complete'


def test_truncated_and_garbage_bags_are_damaged_or_refused(tmp_path):
    demo = make_demos(1)[0]
    # Plain rosbags writes one chunk per MiB: cut, nothing is left, and the bag says so.
    bag = write_demo_bag(tmp_path / 'trunc', demo)
    mcap = bag / 'trunc.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(BagError, match='damaged: nothing readable in trunc.mcap'):
        inspect_bag(bag)
    # Our writer flushes chunks often: a cut file keeps every complete chunk.
    ours = tmp_path / 'ours'
    with DemoBagWriter(ours) as w:
        w.add_topic('/wam/tool_pose', POSE)
        for i in range(200):
            w.write('/wam/tool_pose', 10**9 + i, _pose_bytes(i))
            if i % 10 == 9:
                w.flush()
    mcap = ours / 'ours.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    read = read_bag(ours)
    assert read.summary.state == 'damaged'
    assert read.summary.note.startswith('damaged (ours.mcap: truncated record at byte ')
    xs = [m.msg.pose.position.x for m in read.topic('/wam/tool_pose')]
    assert 0 < len(xs) < 200 and len(xs) % 10 == 0 and xs == [float(i) for i in range(len(xs))]

    garbage = tmp_path / 'garbage'
    garbage.mkdir()
    (garbage / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not: a: mapping')
    (garbage / 'garbage.mcap').write_bytes(b'not an mcap at all')
    with pytest.raises(BagError, match='not an mcap file'):
        read_bag(garbage)

    empty = tmp_path / 'empty'
    empty.mkdir()
    (empty / 'empty.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='empty'):
        read_bag(empty)

    bad_meta = write_demo_bag(tmp_path / 'badmeta', demo)
    (bad_meta / 'metadata.yaml').write_text(': : :\n\t- nonsense')
    summary = inspect_bag(bad_meta)  # the mcap itself is fine: all recovered
    assert (
        summary.state == 'damaged'
        and summary.message_count == len(demo.t) + summary.topics['/dough/pose'].count
    )

    with pytest.raises(BagError, match='does not exist'):
        read_bag(tmp_path / 'nope')
    (tmp_path / 'notes.txt').write_text('hello')
    with pytest.raises(BagError, match='not a bag'):
        read_bag(tmp_path / 'notes.txt')


def test_sqlite3_and_bare_mcap_bags_are_read(tmp_path):
    demo = make_demos(1, seed=4)[0]
    bag = write_demo_bag(tmp_path / 'sq', demo, storage='sqlite3')
    read = read_bag(bag, ['/wam/tool_pose'])
    assert read.summary.storage == 'sqlite3' and read.summary.state == 'complete'
    got = np.array([[m.msg.pose.position.x, m.msg.pose.position.y, m.msg.pose.position.z]
                    for m in read.topic('/wam/tool_pose')])
    np.testing.assert_allclose(got, demo.x)
    assert '/dough/pose' not in read.messages and '/dough/pose' in read.summary.topics
    mcap_bag = write_demo_bag(tmp_path / 'mc', demo)
    bare = read_bag(mcap_bag / 'mc.mcap')
    assert bare.summary.state == 'complete' and len(bare.topic('/wam/tool_pose')) == len(demo.t)


def test_find_bags_lists_bags_and_says_why_other_entries_are_not(tmp_path):
    demo = make_demos(1)[0]
    write_demo_bag(tmp_path / 'b_sqlite', demo, storage='sqlite3')
    write_demo_bag(tmp_path / 'a_mcap', demo)
    (tmp_path / 'notes.txt').write_text('x')
    (tmp_path / 'empty_folder').mkdir()
    (tmp_path / '.hidden').mkdir()
    (tmp_path / 'loose.mcap').write_bytes(b'')
    bags, ignored = find_bags(tmp_path)
    assert [b.name for b in bags] == ['a_mcap', 'b_sqlite', 'loose.mcap']
    reasons = {p.name: r for p, r in ignored}
    assert set(reasons) == {'notes.txt', 'empty_folder'}
    assert (
        'not a bag' in reasons['notes.txt'] and 'without metadata.yaml' in reasons['empty_folder']
    )
    with pytest.raises(ValueError, match='does not exist'):
        find_bags(tmp_path / 'missing')


def test_resolve_under_root_refuses_paths_outside(tmp_path):
    root = tmp_path / 'root'
    (root / 'bags').mkdir(parents=True)
    assert resolve_under_root('bags', root) == (root / 'bags').resolve()
    assert resolve_under_root(root / 'bags', root) == (root / 'bags').resolve()
    assert resolve_under_root('new/sub', root) == (root / 'new' / 'sub').resolve()
    for bad in ('..', '../other', '/etc', 'bags/../../x'):
        with pytest.raises(ValueError, match='outside data_root'):
            resolve_under_root(bad, root, what='bag_dir')
    (root / 'link').symlink_to(tmp_path)
    with pytest.raises(ValueError, match='outside data_root'):
        resolve_under_root('link/elsewhere', root)
    with pytest.raises(ValueError, match='empty'):
        resolve_under_root('', root)


def _write_poses(path, storage, values, mode=None):
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}[storage]
    writer = Writer(path, version=9, storage_plugin=plugin)
    if mode is not None:
        writer.set_compression(getattr(CompressionMode, mode), CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection('/wam/tool_pose', POSE, typestore=default_typestore())
        for i in values:
            writer.write(conn, 10**9 + i * 2_000_000, _pose_bytes(i))
    return path


@pytest.mark.parametrize('storage, mode', [('sqlite3', 'FILE'), ('sqlite3', 'MESSAGE'),
                                           ('mcap', 'FILE'), ('mcap', 'STORAGE')])
def test_compressed_bags_are_read(tmp_path, storage, mode):
    bag = _write_poses(tmp_path / 'z', storage, range(30), mode)
    read = read_bag(bag)
    assert read.summary.state == 'complete', read.summary.note
    assert [m.msg.pose.position.x for m in read.topic('/wam/tool_pose')] == list(range(30))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_bag_split_over_two_files_is_read_whole(tmp_path, storage):
    suffix = {'mcap': '.mcap', 'sqlite3': '.db3'}[storage]
    first = _write_poses(tmp_path / 'split', storage, range(20))
    second = _write_poses(tmp_path / 'part', storage, range(20, 50))
    (second / f'part{suffix}').rename(first / f'split_1{suffix}')
    yaml = YAML(typ='safe')
    meta = yaml.load((first / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['relative_file_paths'].append(f'split_1{suffix}')
    with (first / 'metadata.yaml').open('w') as f:
        yaml.dump(meta, f)
    read = read_bag(first)
    assert read.summary.state == 'complete' and read.summary.message_count == 50
    assert [m.msg.pose.position.x for m in read.topic('/wam/tool_pose')] == list(range(50))
    (first / f'split_1{suffix}').unlink()       # a part lost: what is left is read, and said
    summary = inspect_bag(first)
    assert summary.state == 'damaged' and summary.message_count == 20
    assert summary.note == (f'damaged (metadata.yaml lists split_1{suffix}, not in the bag '
                            f'folder); read the {storage} file directly: 20 messages')
