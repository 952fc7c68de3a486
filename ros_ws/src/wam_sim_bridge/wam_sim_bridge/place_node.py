"""The place scene's topics on the ``wam_sim`` node: its frames as trackers would publish them.

With ``scene: place`` the node (:mod:`.wam_sim`) wires a :class:`PlaceTopics` to its
:class:`~.place_sim.PlaceSimulation`:

* published at the camera rate (15 Hz default, simulated time, stamped like the tool pose):
  ``/fixture/pose`` and ``/target/pose`` (PoseStamped in ``frame_id``), the task's object
  frame (where the object's centre is when it sits in the fixture, yaw of the fixture) and
  target frame (centre of its top), as trackers of the fixture and the target would; and
  ``/object/ground_truth`` (PoseStamped), the object's true centre and orientation
  (simulator only, like ``/dough/ground_truth``);
* ``/wam_sim/gripper`` (String, transient local, on change): ``holding`` or ``open``;
* subscribed: ``/wam_sim/fixture_command`` and ``/wam_sim/target_command`` (PoseStamped:
  x, y and the yaw of the orientation; z ignored, the heights are the scene's), which move the
  fixture (with the object unless it is held) or the target.

Remap the topics (``-r /fixture/pose:=/my/topic``) to match a task's configuration.
"""
from __future__ import annotations

from typing import Any

from geometry_msgs.msg import PoseStamped
from std_msgs.msg import String

from tp_gmm_core.frames import normalize_quaternion, quaternion_to_rotation
from tp_gmm_core.tasks.approach_place import TablePose
from tp_gmm_runtime.messages import arrays_to_pose

from .kinematics import tool_yaw
from .place_sim import PlaceSimulation

__all__ = ['PlaceTopics']

_FRAME_TOPICS = {'fixture': '/fixture/pose', 'target': '/target/pose'}
_COMMAND_TOPICS = {'fixture': '/wam_sim/fixture_command', 'target': '/wam_sim/target_command'}


def _yaw(msg: PoseStamped) -> float:
    """Yaw of the x axis of a pose's orientation (any non-zero scale; ValueError if zero)."""
    o = msg.pose.orientation
    return tool_yaw(quaternion_to_rotation(normalize_quaternion([o.x, o.y, o.z, o.w])))


class PlaceTopics:
    """Publishers and subscriptions of the place scene on ``node`` (module doc).

    Parameters
    ----------
    node : WamSimNode
        Gives ``frame_id``, its QoS and its logger.
    sim : PlaceSimulation
    qos : dict
        ``'frames'``, ``'latched'`` and ``'command'`` QoS profiles (the driver side's).
    callback_group
        Of the command subscriptions.
    """

    def __init__(self, node: Any, sim: PlaceSimulation, qos: dict[str, Any],
                 callback_group: Any = None) -> None:
        self.node, self.sim, self.frame_id = node, sim, node.frame_id
        self.pubs = {name: node.create_publisher(PoseStamped, topic, qos['frames'])
                     for name, topic in _FRAME_TOPICS.items()}
        self.pub_object = node.create_publisher(PoseStamped, '/object/ground_truth',
                                                qos['frames'])
        self.pub_gripper = node.create_publisher(String, '/wam_sim/gripper', qos['latched'])
        for name, topic in _COMMAND_TOPICS.items():
            node.create_subscription(PoseStamped, topic,
                                     lambda msg, name=name: self._on_command(name, msg),
                                     qos['command'], callback_group=callback_group)

    def publish(self, stamp: Any) -> None:
        """The frames and the object's true pose, stamped ``stamp``; the gripper on change."""
        situation = self.sim.situation
        for name, pose in (('fixture', situation.obj), ('target', situation.target)):
            self.pubs[name].publish(arrays_to_pose(pose.position, pose.quaternion,
                                                   self.frame_id, stamp))
        position, quaternion = self.sim.object_pose()
        self.pub_object.publish(arrays_to_pose(position, quaternion, self.frame_id, stamp))
        changes = self.sim.pop_gripper_changes()
        if changes:
            self.pub_gripper.publish(String(data=changes[-1]))

    def _on_command(self, name: str, msg: PoseStamped) -> None:
        log = self.node.get_logger()
        topic = _COMMAND_TOPICS[name]
        if msg.header.frame_id not in ('', self.frame_id):
            log.warning(f'{topic} ignored: frame_id {msg.header.frame_id!r}, expected '
                        f'{self.frame_id!r} (no tf here)')
            return
        try:
            pose = TablePose(msg.pose.position.x, msg.pose.position.y, _yaw(msg))
        except ValueError as exc:
            log.warning(f'{topic} ignored: {exc}')
            return
        (self.sim.set_fixture if name == 'fixture' else self.sim.set_target)(pose)
        log.info(f'{name} moved to ({pose.x:.3f}, {pose.y:.3f}) yaw {pose.yaw:.3f} rad'
                 + (' (the object with it)' if name == 'fixture' and not self.sim.place.holding
                    else ''))

    def describe(self) -> str:
        """One phrase for the start-up line."""
        return self.sim.place.describe()
