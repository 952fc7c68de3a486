"""cartesian_adapter as a real process over DDS, against a stand-in of the fzi controller's
interface (a node of that name with its stiffness parameters and target topic)."""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from std_msgs.msg import Float64MultiArray

from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
from tp_gmm_nodes.cartesian_bridge import FLAVOURS
from tp_gmm_nodes.launching import node_command
from tp_gmm_runtime.messages import encode_impedance_v2

from ros_helpers import Repeater, RosClient, wait_for

pytestmark = pytest.mark.ros


def test_the_command_becomes_the_controllers_target_and_stiffness(processes, ros_context):
    controller = RosClient(ros_context, 'cartesian_compliance_controller')
    names = FLAVOURS['fzi_compliance'].parameters
    for name in names:
        controller.node.declare_parameter(name, 1.0)
    refuse = {'on': False}

    def check(params):
        return SetParametersResult(successful=not refuse['on'], reason='refused by the test')
    controller.node.add_on_set_parameters_callback(check)
    targets = controller.collect('/cartesian_compliance_controller/target_frame', PoseStamped)
    proc = processes.start('cartesian_adapter', node_command(
        'tp_gmm_nodes.cartesian_adapter', params={'frame_id': 'base_link'}))
    q = rotation_to_quaternion(yaw_rotation(0.4) @ np.diag([1.0, -1.0, -1.0]))
    R = np.array([[np.cos(0.4), np.sin(0.4), 0], [np.sin(0.4), -np.cos(0.4), 0], [0, 0, -1.0]])
    K, Kr = R @ np.diag([300.0, 900.0, 1500.0]) @ R.T, R @ np.diag([8.0, 20.0, 35.0]) @ R.T
    msg = encode_impedance_v2([0.5, 0.1, 0.2], q, K, Kr)
    sender = Repeater(controller.publisher('/wam/impedance_command', Float64MultiArray),
                      lambda: msg, 0.02)
    try:
        assert wait_for(lambda: targets.last is not None, 60.0), proc.output()
        pose = targets.last
        assert pose.header.frame_id == 'base_link'
        assert [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z] == \
            pytest.approx([0.5, 0.1, 0.2])

        def value(name):
            return controller.node.get_parameter(name).value
        assert wait_for(lambda: value('stiffness.trans_z') == pytest.approx(1500.0), 60.0), \
            proc.output()
        assert [value(n) for n in names] == pytest.approx([300, 900, 1500, 8, 20, 35])
        # a controller refusing the update is reported in the log
        refuse['on'] = True
        msg = encode_impedance_v2([0.5, 0.1, 0.2], q, 2 * K, Kr)
        assert wait_for(lambda: 'refused' in proc.output(), 60.0)
        assert value('stiffness.trans_z') == pytest.approx(1500.0)
    finally:
        sender.stop()
        controller.close()
    assert proc.running and 'Traceback' not in proc.output()
