"""cartesian_adapter: the reproducer's impedance command for an existing Cartesian controller.

Subscribes ``command_topic`` (``/wam/impedance_command``, ``impedance_v2`` or ``impedance_v1``)
and, for every command, publishes the target ``geometry_msgs/PoseStamped`` on the
controller's topic (``target_topic``, by default ``<controller>/target_frame`` for fzi
cartesian_controllers, ``<controller>/equilibrium_pose`` for franka's example controller),
and sets the controller's stiffness parameters through its ``<controller>/set_parameters``
service (rcl_interfaces/SetParameters) at most ``parameter_rate`` times a second, when they
changed by more than ``parameter_tolerance``. A refused parameter update, a command that
cannot be mapped, or stiffness coupling the controller cannot represent is logged. The
mapping lives in :mod:`tp_gmm_nodes.cartesian_bridge`; this node only wires ROS to it.
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import Float64MultiArray

from tp_gmm_runtime import qos
from tp_gmm_runtime.messages import arrays_to_pose, decode_impedance
from tp_gmm_runtime.node_runtime import ConfiguredNode, run_node

from .cartesian_bridge import CartesianAdapterConfig, parameters_changed, setpoint

__all__ = ['CartesianAdapter', 'main']


class CartesianAdapter(ConfiguredNode, name='cartesian_adapter', config=CartesianAdapterConfig):
    """Wires the command subscription, the target publisher and the parameter client."""

    def wire(self, c: CartesianAdapterConfig) -> None:
        self.pub_target = self.create_publisher(PoseStamped, c.target(), qos.RELIABLE)
        self.client = self.create_client(SetParameters, f'{c.controller_node()}/set_parameters')
        self.create_subscription(Float64MultiArray, c.command_topic, self._on_command,
                                 qos.RELIABLE)
        self.create_timer(1.0 / c.parameter_rate, self._push_parameters)
        self._wanted: dict[str, float] | None = None
        self._sent: dict[str, float] | None = None
        self._pending = None
        self._warned: set[str] = set()
        self.get_logger().info(f'ready: {c.command_topic} -> {c.target()} and the stiffness '
                               f'parameters of {c.controller_node()} ({c.flavour})')

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    def _on_command(self, msg: Float64MultiArray) -> None:
        c = self.config
        try:
            sp = setpoint(decode_impedance(msg), c.flavour, compliance_frame=c.compliance_frame,
                          default_rotational_stiffness=c.default_rotational_stiffness)
        except ValueError as exc:
            self._warn_once(f'bad: {exc}', f'command not mapped: {exc}')
            return
        if sp.dropped_coupling > 0.1:
            self._warn_once('coupling', f'the controller takes a diagonal stiffness: coupling '
                                        f'of up to {100 * sp.dropped_coupling:.0f} % of the '
                                        'diagonal is dropped (logged once)')
        self.pub_target.publish(arrays_to_pose(sp.position, sp.quaternion, c.frame_id,
                                               self.get_clock().now().to_msg()))
        self._wanted = sp.parameters

    def _push_parameters(self) -> None:
        wanted = self._wanted
        if wanted is None or (self._pending is not None and not self._pending.done()):
            return
        if not parameters_changed(self._sent, wanted, self.config.parameter_tolerance):
            return
        if not self.client.service_is_ready():
            self._warn_once('service', f'{self.client.srv_name} not available yet: the '
                                       'stiffness is set once it is')
            return
        request = SetParameters.Request()
        request.parameters = [
            Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                      double_value=float(value)))
            for name, value in wanted.items()]
        self._pending = self.client.call_async(request)
        self._pending.add_done_callback(lambda future, sent=dict(wanted): self._done(future,
                                                                                     sent))

    def _done(self, future, sent: dict[str, float]) -> None:
        results = future.result().results if future.result() is not None else []
        refused = [f'{name}: {r.reason}' for name, r in zip(sent, results) if not r.successful]
        if refused or len(results) != len(sent):
            self._warn_once('refused', f'{self.client.srv_name} refused '
                                       f'{"; ".join(refused) or "the update"}')
            return
        self._sent = sent


def main(args: list[str] | None = None) -> int:
    """Entry point (console script ``cartesian_adapter``); ``--help`` lists the parameters."""
    return run_node(CartesianAdapter, args=args, summary=__doc__)


if __name__ == '__main__':
    sys.exit(main())
