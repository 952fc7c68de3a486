"""take_queued on a real subscription: the private take, and its fallback when it fails."""
from __future__ import annotations

import pytest
import rclpy
from std_msgs.msg import String

from tp_gmm_runtime.queued import take_queued

from ros_helpers import wait_for

pytestmark = [pytest.mark.ros]


@pytest.fixture
def node(ros_context):
    n = rclpy.create_node('queued_test', context=ros_context)
    yield n
    n.destroy_node()


def _queued(node, count):
    """A raw subscription with ``count`` messages queued (nothing spins the node)."""
    pub = node.create_publisher(String, '/queued_test', 10)
    sub = node.create_subscription(String, '/queued_test', lambda _: None, 10, raw=True)
    assert wait_for(lambda: pub.get_subscription_count() == 1, 30)
    for i in range(count):
        pub.publish(String(data=f'm{i}'))
    return sub


def test_the_private_take_takes_every_queued_message_in_order(node):
    sub = _queued(node, 3)
    taken = []
    assert wait_for(lambda: taken.extend(take_queued(sub).messages) or len(taken) == 3, 30)
    assert all(isinstance(m, bytes) and f'm{i}'.encode() in m for i, (m, _) in enumerate(taken))
    assert all(info['source_timestamp'] <= info['received_timestamp'] for _, info in taken)
    assert take_queued(sub) == ([], None)


def test_a_changed_private_call_falls_back_with_its_reason_and_leaves_the_queue(node):
    sub = _queued(node, 2)

    def changed(subscription):
        raise TypeError('take_message() takes 2 positional arguments but 3 were given')
    result = take_queued(sub, take=changed)
    assert result.messages == []
    assert result.fallback.startswith('rclpy take failed (TypeError: take_message()')
    # The queue is left to the public path (the executor), here taken by the real call.
    left = []
    assert wait_for(lambda: left.extend(take_queued(sub).messages) or len(left) == 2, 30)
