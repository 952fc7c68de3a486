"""The reproducer as a real process over DDS for a task other than the dough (issue 14).

Three frames (robot, object, target) from their own topics and a
:class:`~tp_gmm_core.PoseTPGMM` of the approach-and-place task: a model of other frames is
refused with the reason (log, status, start answer), the pose model is served, the products
follow the frames with their dims in the header, and the commanded pose, planned ('lqt', the
default) from the measured one, follows the products while the object moves during the
movement.
"""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray
from std_srvs.srv import Trigger

from tp_gmm_core import PoseTPGMM
from tp_gmm_core import quaternion as quat
from tp_gmm_core.tasks import (
    PlaceSituation,
    TablePose,
    approach_place_demo,
    demonstration_place_situations,
    place_dataset_from_demos,
)
from tp_gmm_nodes.launching import node_command
from tp_gmm_nodes.task_layout import POSE_DIMS, FrameSpec, TaskLayout
from tp_gmm_runtime.messages import arrays_to_pose, decode_impedance, decode_products

from fault_helpers import served_products, small_model
from ros_helpers import LATCHED, RosClient, collect_sent, quiet, start_reproducer, wait_for

pytestmark = pytest.mark.ros

FRAMES = (FrameSpec('robot', ''), FrameSpec('object', '/place/object'),
          FrameSpec('target', '/place/target'))
PARAMS = {'frame_names': [f.name for f in FRAMES], 'frame_topics': [f.topic for f in FRAMES],
          'frame_modes': [f.mode for f in FRAMES], 'orientation_frame': '', 'floor_frame': '',
          'frame_status_topic': '', 'control_rate': 100.0, 'duration': 3.0,
          'start_blend_duration': 0.0}
"""The reproducer configured for the three-frame task (no dough, no detector status)."""


@pytest.fixture(scope='module')
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp('models')
    rng = np.random.default_rng(5)
    demos = [approach_place_demo(s, rng=rng, rate=10)
             for s in demonstration_place_situations(rng, 5)]
    X, A, b, lengths = place_dataset_from_demos(demos)
    model = PoseTPGMM(8, covariance_type='time_coupled').fit(X, A, b, lengths=lengths)
    place = model.save(folder / 'place.npz', training={
        'task': TaskLayout(FRAMES, POSE_DIMS).to_header(), 't_max': 10.0})
    dough = folder / 'dough.npz'
    small_model(dough, seed=3, n_components=3, duration=3.0)
    return place, PoseTPGMM.load(place), dough


class _Poses:
    def __init__(self, client):
        self.pubs = {f.name: client.publisher(f.topic, PoseStamped) for f in FRAMES if f.topic}

    def publish(self, situation):
        for name, pose in (('object', situation.obj), ('target', situation.target)):
            self.pubs[name].publish(arrays_to_pose(pose.position, pose.quaternion, 'wam_base'))


def test_a_three_frame_pose_model_is_served_with_the_frames_moving(processes, ros_context,
                                                                   models):
    place_path, model, dough_path = models
    proc = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer',
                                                      params=PARAMS))
    client = RosClient(ros_context)
    products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
    commands = collect_sent(client, '/wam/impedance_command', Float64MultiArray)
    status = collect_sent(client, '/reproducer/status', String, LATCHED)
    model_pub = client.publisher('/tp_gmm/model', UInt8MultiArray, LATCHED)
    tool_pub = client.publisher('/wam/tool_pose', PoseStamped)
    poses = _Poses(client)
    timer = client.node.create_timer(0.01, lambda: tool_pub.publish(arrays_to_pose(
        [0.4, 0.0, 0.4], [1.0, 0.0, 0.0, 0.0], 'wam_base')))
    try:
        # A dough model (frames robot, dough) is refused, with the reason everywhere.
        model_pub.publish(UInt8MultiArray(data=dough_path.read_bytes()))
        reason = ("the model was trained with frames ['robot', 'dough'] but the node is "
                  "configured for ['robot', 'object', 'target']")
        assert proc.wait_for_output(f'rejected the model from /tp_gmm/model: {reason}', 120), \
            proc.output()
        assert wait_for(lambda: status.last is not None and reason in status.last.data, 60)
        res = client.call(Trigger, '/reproducer/start')
        assert not res.success and reason in res.message, res.message

        model_pub.publish(UInt8MultiArray(data=place_path.read_bytes()))
        assert wait_for(lambda: status.last.data == 'idle: model loaded', 60), proc.output()
        res = client.call(Trigger, '/reproducer/start')
        assert not res.success and 'no valid object frame received on /place/object' in \
            res.message, res.message

        first = PlaceSituation(TablePose(0.5, 0.25, 0.3), TablePose(0.55, -0.25, -0.4))
        assert wait_for(lambda: (poses.publish(first), len(products) > 0)[1], 60)
        got = decode_products(products.last)
        A, b = first.frames()
        ref = served_products(model, A, b, **PARAMS)
        assert (got.kind, got.n_frames, got.means.shape) == ('pose', 3, (8, 8))
        np.testing.assert_allclose(got.means, ref.means, atol=1e-9)
        np.testing.assert_allclose(got.covariances, ref.covariances, rtol=1e-6, atol=1e-12)

        res = start_reproducer(client)
        assert res.success and 'on R^3 x S^3' in res.message, res.message     # the pose model
        assert 'object at (0.500, 0.250, 0.030), target at (0.550, -0.250, 0.030)' in res.message
        assert wait_for(lambda: len(commands) > 20, 60)
        first_command = decode_impedance(commands.messages[0])
        np.testing.assert_allclose(first_command.position, [0.4, 0.0, 0.4], atol=1e-9)
        assert quat.angle_between(first_command.quaternion,
                                  [1.0, 0.0, 0.0, 0.0]) < 1e-6   # planned from the measured

        # The object turns during the approach: new products, the orientation follows them.
        seq = decode_products(products.last).frames_seq
        moved = PlaceSituation(TablePose(0.52, 0.27, 0.8), first.target)
        poses.publish(moved)
        assert wait_for(lambda: decode_products(products.last).frames_seq > seq, 60)
        A2, b2 = moved.frames()
        np.testing.assert_allclose(decode_products(products.last).means,
                                   served_products(model, A2, b2, **PARAMS).means, atol=1e-6)
        assert wait_for(lambda: status.last.data == 'done', 60), status.last.data
        assert wait_for(lambda: quiet(commands, 1.0), 60)
        final = decode_impedance(commands.last)                  # at t = duration = 3 s
        end_q = model.reproduce([3.0], A2, b2)[0][0, 3:]         # what the plan tracks
        old_q = model.reproduce([3.0], A, b)[0][0, 3:]
        assert quat.angle_between(old_q, end_q) > 1e-2             # the move mattered,
        # and the re-planned orientation followed the new products (end within a degree).
        assert quat.angle_between(final.quaternion, end_q) < np.radians(1.0)
        assert proc.running
    finally:
        client.node.destroy_timer(timer)
        client.close()
    assert processes.stop('reproducer') == 0, proc.output()
