"""The worked example's measurement of the simulated arm keeps what was published after it
began: a starved operator's backlog of before it is not counted (it made a demonstration's bag
look 345 tool poses short of what the operator counted, beside two busy processes)."""
from __future__ import annotations

import time

import pytest
from geometry_msgs.msg import PoseStamped

from tp_gmm_examples.example_place import DEFAULT_CONFIG
from tp_gmm_examples.example_place_report import PlaceTaskConfig
from tp_gmm_examples.example_place_sim import SimDriver

from ros_helpers import RosClient

pytestmark = [pytest.mark.ros]


def _pose(stamp_s: float) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), int(stamp_s % 1 * 1e9)
    msg.pose.orientation.w = 1.0
    return msg


def test_tool_poses_published_before_the_measurement_began_are_not_counted(ros_context):
    client = RosClient(ros_context, 'sim_driver_test')
    try:
        driver = SimDriver(client, PlaceTaskConfig.load(DEFAULT_CONFIG))
        driver.follow_from()
        began = driver.since_ns
        # Delivered now, in publication order: two from before follow_from, two after it.
        for published, stamp in ((began - 500_000_000, 1.0), (began - 1, 1.5),
                                 (began, 2.0), (time.time_ns(), 2.5)):
            driver._on_tool(_pose(stamp), {'source_timestamp': published})
        driver.idle()
    finally:
        client.close()
    assert driver.measured()[:, 1].tolist() == [2.0, 2.5]
